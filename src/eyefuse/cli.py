"""The eyefuse command line, generated from the experiment registry.

eyefuse list                      the experiments, one line each
eyefuse reproduce NAME [options]  run one experiment, print it beside the paper, write files
eyefuse demo [options]            the main job (see `eyefuse demo --help`)
eyefuse replay FILE [--method X]  re-run a recorded servo run offline (`eyefuse.nodes.replay`)
eyefuse ui [options]              the operator's page beside a running rig (`eyefuse.ui`)
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .errors import EyefuseError

__all__ = ["main"]


def _int_at_least(low: int, text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: an integer >= {low}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"{value} is not allowed: an integer >= {low}")
    return value


def _positive_int(text: str) -> int:
    return _int_at_least(1, text)


def _seed(text: str) -> int:
    """A seed numpy accepts: an integer >= 0."""
    return _int_at_least(0, text)


def _perspective_argument(parser: argparse.ArgumentParser, which: str) -> None:
    from .scene.keyed_goal import DEFAULT_PERSPECTIVE, Perspective

    parser.add_argument(
        "--perspective",
        choices=[p.value for p in Perspective],
        default=None,
        help=f"{which}: the goal images of the refined stages, for the perspective of the "
        "95 mm goal offset: calibrated (the cameras self-calibrated from the frames so far, "
        "the block's pose triangulated), secant (a measured move, a pinhole's extrapolation), "
        f"none (default {DEFAULT_PERSPECTIVE.value}; docs/orientation.md)",
    )


def _parser() -> argparse.ArgumentParser:
    from .experiments import EXPERIMENTS, load_all
    from .scene.procedure import PROCEDURES

    load_all()
    parser = argparse.ArgumentParser(
        prog="eyefuse",
        description="Uncalibrated hand-eye coordination with redundant cameras "
        "(Scheering & Kersting): position a tool point without calibrating the cameras.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub.add_parser("list", help="list the experiments that `reproduce` runs")
    rep = sub.add_parser(
        "reproduce",
        help="run an experiment, print it beside the paper's numbers, write JSON/CSV/PNG",
        description="Experiments: "
        + "; ".join(f"{e.name}: {e.summary}" for e in EXPERIMENTS.values()),
    )
    rep.add_argument(
        "name",
        choices=sorted(EXPERIMENTS),
        metavar="NAME",
        help="experiment name (see `eyefuse list`)",
    )
    rep.add_argument(
        "--runs",
        type=_positive_int,
        default=None,
        help="Monte Carlo runs per cell (default: the experiment's own)",
    )
    rep.add_argument("--seed", type=_seed, default=1, help="random seed >= 0 (default 1)")
    rep.add_argument(
        "--out",
        type=Path,
        default=Path("out"),
        help="directory for NAME.json, CSV and PNG files (default ./out)",
    )
    rep.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    rep.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        help="worker processes for the scene experiments' runs and the chunks of Tables 1-2 "
        "and Figures 2-3 (default: one per core; the numbers do not depend on it)",
    )
    rep.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run those runs or chunks on Ray: auto (a local Ray with --workers CPUs) "
        "or a cluster's HOST:PORT (the `cluster` extra)",
    )
    rep.add_argument(
        "--resume",
        action="store_true",
        help="skip the cells an interrupted run with the same settings finished (kept in "
        "OUT/.eyefuse-cells until the run completes)",
    )
    rep.add_argument(
        "--chunk-runs",
        type=_positive_int,
        default=None,
        metavar="N",
        help="Monte Carlo runs simulated at once (default: as many as a quarter of the "
        "free memory, at most 1 GiB, holds, at most 2000); the numbers do not depend on it",
    )
    _marking_arguments(rep, " (table4 only)")
    rep.add_argument(
        "--method",
        choices=[m for m in PROCEDURES if m != "paper"],
        default=None,
        help="table4 only: the procedure run beside the paper's (default km-rls; selfcal: "
        "the self-calibrating perspective estimator, docs/selfcal.md)",
    )
    _perspective_argument(rep, "keyed only")
    rep.add_argument(
        "--no-paper",
        action="store_true",
        help="table4 only: run the --method procedure alone, not beside the paper's (half "
        "the runs)",
    )
    demo = sub.add_parser("demo", help="the main job: position a tool with uncalibrated cameras")
    demo.add_argument(
        "--config",
        type=Path,
        default=None,
        help="scene TOML file (examples/scene.toml holds the defaults; not with --sim)",
    )
    demo.add_argument(
        "--out",
        type=Path,
        default=Path("out/demo"),
        help="directory for the report (default ./out/demo)",
    )
    demo.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    demo.add_argument(
        "--sim",
        action="store_true",
        help="the pinhole simulation instead of the MuJoCo scene (no scene extra needed)",
    )
    demo.add_argument(
        "--nodes",
        action="store_true",
        help="run the rig as separate processes on loopback — servo, robot and one node per "
        "camera over Zenoh (docs/nodes.md); writes a recording for `eyefuse replay`",
    )
    demo.add_argument(
        "--ui",
        action="store_true",
        help="the --nodes rig run from the operator's page: mark the target, start, watch, "
        "STOP (docs/ui.md); the page's options below",
    )
    from .ui.server import add_page_arguments

    add_page_arguments(demo)
    demo.add_argument(
        "--method",
        choices=list(PROCEDURES),
        default=None,
        help="paper: the paper's Kalman filter and 2p|1mm; km-rls: eyefuse's estimator with "
        "gain 0.7 and the covariance stop (default: the config's procedure, the paper's; "
        "with --sim: the paper's at its reproduced settings; docs/scene.md)",
    )
    _marking_arguments(demo, "")
    _perspective_argument(demo, "--task keyed only")
    demo.add_argument(
        "--task",
        choices=("peg", "keyed"),
        default="peg",
        help="peg: the paper's peg-in-hole (default); keyed: a square peg into a block "
        "turned and tilted at random, position and orientation (docs/orientation.md)",
    )
    from .nodes.cli import add_parser as add_node_parser
    from .nodes.replay import __doc__ as replay_doc
    from .nodes.replay import add_arguments as add_replay_arguments

    add_node_parser(sub)
    from .ui.server import __doc__ as ui_doc
    from .ui.server import add_arguments as add_ui_arguments

    add_ui_arguments(
        sub.add_parser(
            "ui",
            help="the operator's page beside a running rig (docs/ui.md)",
            description=ui_doc,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
    )
    add_replay_arguments(
        sub.add_parser(
            "replay",
            help="re-run a recorded servo run offline",
            description=replay_doc,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
    )
    return parser


def _marking_arguments(parser: argparse.ArgumentParser, only: str) -> None:
    """--target, --tool and --centres: how the scene's marks are found (docs/scene.md)."""
    parser.add_argument(
        "--target",
        choices=["every-view", "one-view"],
        default=None,
        help=f"how the target is marked{only}: by its colour in every camera (default) or "
        "in one camera and found in the others along the epipolar line of the cameras "
        "self-calibrated by a survey",
    )
    parser.add_argument(
        "--tool",
        choices=["mark", "motion"],
        default=None,
        help=f"how the tool is found{only}: its orange mark (default) or its motion in a "
        "survey of known moves",
    )
    parser.add_argument(
        "--centres",
        choices=["enclosing-circle", "outline"],
        default=None,
        help=f"where a mark's centre is{only}: its blob's enclosing circle (default) or a "
        "sub-pixel fit of its outline (the hole's ellipse), the goal taken from the "
        "ring's centre (docs/selfcal.md)",
    )


def _list() -> int:
    """The experiments, grouped by the folder they live in (paper, beyond)."""
    from .experiments import EXPERIMENTS, GROUPS

    width = max(len(n) for n in EXPERIMENTS)
    for group in GROUPS:
        print(f"{group}:")
        for e in sorted(EXPERIMENTS.values(), key=lambda e: e.name):
            if e.group == group:
                runs = f"{e.default_runs} run" + ("s" if e.default_runs != 1 else "")
                print(f"  {e.name.ljust(width)}  {e.summary}  [{runs}]")
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from .experiments import Options, get

    experiment = get(args.name)
    scene = tuple(
        (key, value)
        for key in ("target", "tool", "centres", "method")
        if (value := getattr(args, key)) is not None
    ) + ((("paper", "no"),) if args.no_paper else ())
    if scene and experiment.name != "table4":
        from .errors import ConfigError

        key = scene[0][0]
        raise ConfigError(f"--{key}", scene[0][1], "only with table4 (the scene's experiment)")
    if args.perspective is not None:
        if experiment.name != "keyed":
            from .errors import ConfigError

            raise ConfigError("--perspective", args.perspective, "only with keyed")
        scene += (("perspective", args.perspective),)
    options = Options(
        runs=args.runs,
        seed=args.seed,
        out=args.out,
        progress=not args.no_progress,
        workers=args.workers,
        ray=args.ray,
        resume=args.resume,
        chunk_runs=args.chunk_runs,
        scene=scene,
    )
    start = time.perf_counter()
    report = experiment.run(options)
    print(report.text)
    print(
        f"\n{experiment.name}: {time.perf_counter() - start:.1f} s; wrote "
        + ", ".join(str(p) for p in report.files)
    )
    return 0


def _demo(args: argparse.Namespace) -> int:
    from .experiments.common import check_out

    check_out(args.out)
    if (args.sim or args.nodes) and (args.target or args.tool or args.centres):
        from .errors import ConfigError

        flag = "--target" if args.target else "--tool" if args.tool else "--centres"
        raise ConfigError(
            flag,
            args.target or args.tool or args.centres,
            "only in the in-process scene (not with --sim or --nodes)",
        )
    if args.task == "keyed":
        return _keyed_demo(args)
    if args.perspective is not None:
        from .errors import ConfigError

        raise ConfigError("--perspective", args.perspective, "only with --task keyed")
    if args.sim:
        from .errors import ConfigError
        from .experiments.demos import run_sim_demo

        if args.config is not None:
            raise ConfigError(
                "--config", str(args.config), "no file with --sim (it describes the MuJoCo scene)"
            )
        if args.nodes:
            raise ConfigError("--nodes", True, "not with --sim (the nodes run the MuJoCo scene)")
        if args.ui:
            raise ConfigError("--ui", True, "not with --sim (the page shows the MuJoCo rig)")
        print(run_sim_demo(out=args.out, seed=args.seed, method=args.method or "paper"))
        return 0
    if args.ui:
        from .ui.demo import UiDemo, run_ui_demo
        from .ui.server import load_token

        page = UiDemo(args.host, args.port, load_token(args.token_file), args.image_hz)
        run_ui_demo(args.config, args.out, args.seed, args.method, page, on_ready=print)
        return 0
    if args.nodes:
        from .experiments.demos import run_nodes_demo

        print(run_nodes_demo(args.config, args.out, args.seed, args.method))
        return 0
    from msgspec.structs import replace

    from .experiments.demos import run_demo
    from .scene.config import load_demo_config
    from .scene.procedure import with_method

    config = load_demo_config(args.config)
    if args.method is not None:
        config = replace(config, procedure=with_method(config.procedure, args.method))
    marking = {k: v for k in ("target", "tool", "centres") if (v := getattr(args, k)) is not None}
    if marking:
        config = replace(config, marking=replace(config.marking, **marking))
    print(run_demo(config, args.out, args.seed).text())
    return 0


def _keyed_demo(args: argparse.Namespace) -> int:
    """`eyefuse demo --task keyed`: the in-process scene only."""
    from msgspec.structs import replace

    from .errors import ConfigError
    from .experiments.keyed_demo import run_keyed_demo

    for flag, value in (("--sim", args.sim), ("--nodes", args.nodes), ("--ui", args.ui)):
        if value:
            raise ConfigError(flag, True, "not with --task keyed (the in-process scene only)")
    for flag, value in (("--target", args.target), ("--tool", args.tool)):
        if value is not None:
            raise ConfigError(flag, value, "not with --task keyed (its marks are found by hue)")
    config = None
    if args.config is not None or args.method is not None:
        from .experiments.beyond.keyed import base_config
        from .scene.config import load_demo_config
        from .scene.procedure import with_method

        config = load_demo_config(args.config) if args.config is not None else base_config()
        if args.method is not None:
            config = replace(config, procedure=with_method(config.procedure, args.method))
    print(run_keyed_demo(config, args.out, args.seed, args.perspective).text())
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `eyefuse` command."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "list":
            return _list()
        if args.command == "reproduce":
            return _reproduce(args)
        if args.command == "replay":
            from .nodes.replay import run as run_replay

            return run_replay(args)
        if args.command == "ui":
            from .ui.server import run as run_ui

            return run_ui(args)
        if args.command == "node":
            from .nodes.cli import run as run_node

            return run_node(args)
        return _demo(args)
    except EyefuseError as error:
        print(f"eyefuse: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: a sweep has saved every cell it finished
        print(
            "eyefuse: interrupted (a sweep such as table4 goes on from its finished cells "
            "with --resume)",
            file=sys.stderr,
        )
        return 130
    except BrokenPipeError:  # `eyefuse reproduce table1 | head` closed the pipe
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
