"""Count every broken invariant over the fuzz suite's rigs, instead of stopping at the first.

    python benchmarks/fuzz_sweep.py                      # the CI profile: 200 rigs x 50 runs
    EYEFUSE_FUZZ=long python benchmarks/fuzz_sweep.py    # 20 000 rigs x 50 runs = 10^6

Runs the hypothesis test of `tests/fuzz/test_servo_fuzz.py` with its own profile, but
records each rig's verdict (`tests/fuzz/adversarial.run_case`) and lets it pass, so the
counts cover every rig drawn. Prints the counts by kind and the first rigs that broke one.
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import tests.fuzz.test_servo_fuzz as fuzz
from tests.fuzz.adversarial import Case, Verdict


def main() -> None:
    real = fuzz.run_case
    runs: Counter[str] = Counter()
    rigs: Counter[str] = Counter()
    bad: list[tuple[dict[str, int], Case]] = []
    seen = 0
    start = time.perf_counter()

    def recording(case: Case, n_runs: int) -> Verdict:
        nonlocal seen
        verdict = real(case, n_runs)
        seen += 1
        rigs["refused"] += verdict.refused
        if verdict.broken:
            rigs["any"] += 1
            bad.append((dict(verdict.broken), case))
        for kind, count in verdict.broken.items():
            runs[kind] += count
            rigs[kind] += 1
        return Verdict(Counter(), 0.0, False)

    fuzz.run_case = recording  # type: ignore[assignment]
    fuzz.test_no_invariant_breaks_in_an_adversarial_world()
    seconds = time.perf_counter() - start
    print(f"{seen} rigs x {fuzz.RUNS} runs in {seconds:.0f} s; rigs with a violation: "
          f"{rigs['any']}; refused before moving: {rigs['refused']}")  # fmt: skip
    for kind in sorted(runs):
        print(f"  {kind}: {runs[kind]} runs in {rigs[kind]} rigs")
    for broken, case in bad[:10]:
        print("   ", broken, case)


if __name__ == "__main__":
    main()
