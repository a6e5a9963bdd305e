"""Camera node throughput: capture + track on a 640x480 video file, frames per second.

    python benchmarks/bench_camera.py [--frames 900] [--bus] [--cpu 0] [--json FILE]

Writes a synthetic video (OpenCV VideoWriter, mp4v): a textured grey background, the
orange tool mark moving on a Lissajous path at up to 4 px per frame, the green target
annulus still (`vision.draw.draw_marks`). Then, on one core (the process pinned to
`--cpu`, OpenCV's threads 1):
  decode       the video source alone (grab, decode, BGR -> RGB)
  track        the camera node's loop without the bus: `VideoSource.capture` and
               `MarkTracker.track` per frame (marking in the first)
  lost         the same loop when the tool mark is out of view in every frame (the
               tracker's worst case: a failed match, then a colour search of +-200 px)
  bus          (--bus) the whole node, `CameraNode.run`, publishing `Points` through a
               real Zenoh bus on loopback to a subscriber in the same process
and checks the tracked tool against the drawn truth. Figures go in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import socket
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from eyefuse._optional import import_cv2
from eyefuse.experiments.common import write_json_at
from eyefuse.nodes.schema import new_key
from eyefuse.vision.draw import draw_marks
from eyefuse.vision.marks import MarkTracker

SIZE = (640, 480)
TARGET_PX = np.array([401.3, 322.6])


def tool_path(k: int) -> np.ndarray:
    """(2,) the tool mark's centre in frame k, px (at most about 4 px per frame)."""
    return np.array([320.0 + 180.0 * np.sin(0.021 * k), 200.0 + 110.0 * np.sin(0.033 * k + 1.0)])


def write_video(path: Path, frames: int, seed: int = 0, hidden: bool = False) -> None:
    """The synthetic video; `hidden`: the tool mark out of view (the tracker searches)."""
    cv2 = import_cv2()
    rng = np.random.default_rng(seed)
    w, h = SIZE
    v, u = np.mgrid[0:h, 0:w]
    base = 120 + 40 * np.sin(u / 37.0) * np.cos(v / 23.0)  # texture under the marks
    background = np.clip(base[..., None] + rng.normal(0, 6, (h, w, 3)), 0, 255).astype(np.uint8)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, SIZE)
    if not writer.isOpened():
        raise SystemExit("OpenCV cannot write mp4v video here")
    for k in range(frames):
        noisy = background.astype(np.int16) + rng.integers(-3, 4, (h, w, 1), dtype=np.int16)
        tool = np.array([-100.0, -100.0]) if hidden else tool_path(k)
        image = draw_marks(np.clip(noisy, 0, 255).astype(np.uint8), tool, TARGET_PX)
        writer.write(cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    writer.release()


def bench_decode(path: Path) -> tuple[int, float]:
    from eyefuse.nodes.sources import VideoSource

    source = VideoSource(str(path))
    n, t0 = 0, time.perf_counter()
    while source.capture() is not None:
        n += 1
    source.close()
    return n, time.perf_counter() - t0


def bench_track(path: Path) -> tuple[int, float, float, int]:
    from eyefuse.nodes.sources import VideoSource

    source = VideoSource(str(path))
    tracker = MarkTracker()
    tool = []
    n, t0 = 0, time.perf_counter()
    while (capture := source.capture()) is not None:
        assert capture.image is not None
        marks = tracker.track(capture.image)
        tool.append(marks.tool_px if marks.tool_valid else np.full(2, np.nan))
        n += 1
    seconds = time.perf_counter() - t0
    source.close()
    found = np.array(tool[1:])  # frame 0 marks
    truth = np.array([tool_path(k) for k in range(1, n)])
    moved = (found - found[0]) - (truth - truth[0])
    valid = np.all(np.isfinite(found), axis=1)
    return n, seconds, float(np.sqrt(np.mean(moved[valid] ** 2))), int((~valid).sum())


def bench_lost(path: Path, hidden: Path) -> tuple[int, float]:
    """Marked in the first frame of `path`, then tracking `hidden`: the tool never found."""
    from eyefuse.nodes.sources import VideoSource

    source = VideoSource(str(path))
    tracker = MarkTracker()
    first = source.capture()
    source.close()
    assert first is not None and first.image is not None
    assert tracker.mark(first.image) is None
    source = VideoSource(str(hidden))
    n, t0 = 0, time.perf_counter()
    while (capture := source.capture()) is not None:
        assert capture.image is not None
        assert not tracker.track(capture.image).tool_valid
        n += 1
    seconds = time.perf_counter() - t0
    source.close()
    return n, seconds


def bench_bus(path: Path) -> tuple[int, float]:
    from eyefuse.nodes.camera import CameraNode, CameraSettings
    from eyefuse.nodes.sources import VideoSource
    from eyefuse.nodes.transport import Bus, Network

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    net = Network(f"bench{os.getpid()}", (), (endpoint,))
    got: list[int] = []
    first = threading.Event()
    with Bus(net.hub()) as hub:
        hub.subscribe("camera/*/points", lambda _k, m: (got.append(1), first.set()))
        with Bus(net) as bus:
            time.sleep(1.0)  # let the link come up before the first frame
            source = VideoSource(str(path))
            try:
                node = CameraNode(
                    bus, source, CameraSettings("bench", image_rate_hz=1.0), key=new_key()
                )
                t0 = time.perf_counter()
                node.run()
                seconds = time.perf_counter() - t0
            finally:
                source.close()
            time.sleep(0.5)
        if len(got) < node.seq:
            print(f"bus: {node.seq - len(got)} of {node.seq} Points not received")
    return node.seq, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=900)
    parser.add_argument("--bus", action="store_true", help="also through a Zenoh bus")
    parser.add_argument("--cpu", type=int, default=0, help="the one core to run on")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many")
    parser.add_argument("--json", type=str, default=None)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})
    import_cv2().setNumThreads(1)
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "marks.mp4"
        write_video(path, args.frames)
        n, s = min((bench_decode(path) for _ in range(args.repeats)), key=lambda r: r[1])
        out["decode_fps"] = n / s
        best = min((bench_track(path) for _ in range(args.repeats)), key=lambda r: r[1])
        n, s, rms, lost = best
        out["track_fps"], out["track_rms_px"], out["lost_frames"] = n / s, rms, lost
        hidden = Path(tmp) / "hidden.mp4"
        write_video(hidden, args.frames // 3, hidden=True)
        n, s = min((bench_lost(path, hidden) for _ in range(args.repeats)), key=lambda r: r[1])
        out["lost_fps"] = n / s
        if args.bus:
            n, s = min((bench_bus(path) for _ in range(args.repeats)), key=lambda r: r[1])
            out["bus_fps"] = n / s
    print(f"{args.frames} frames of 640x480 video, one core (cpu {args.cpu})")
    for key, value in out.items():
        print(f"{key:<14} {value:10.2f}")
    if args.json:
        meta = {"machine": platform.processor() or platform.machine(), "frames": args.frames}
        write_json_at(Path(args.json), {**out, **meta})


if __name__ == "__main__":
    main()
