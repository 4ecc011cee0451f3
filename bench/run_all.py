"""Run every benchmark at a modest size and write their results as one table: ``docs/benchmarks.md``.

    .venv/bin/python bench/run_all.py                      # every bench, then docs/benchmarks.md
    .venv/bin/python bench/run_all.py --only sim_speed cdr_speed --out /tmp/b.md
    .venv/bin/python bench/run_all.py --against ../old --out /tmp/against.md --this-out docs/benchmarks.md

Each bench prints its own comparison in one run (graph against in-process, the fast path against the plain one,
...); this script keeps its headline figures and the end of its report. With ``--against DIR`` each bench also
runs from that checkout (its ``bench/`` scripts, its package first on the path), alternating this checkout and
that one ``--pairs`` times, so that a refactor can show that no bench got slower: the table then has both
checkouts' figures side by side (medians over the pairs).
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Bench:
    name: str
    args: tuple[str, ...]
    measures: str
    figures: tuple[tuple[str, str, str], ...]
    """(label, regex with one group, "higher" or "lower" is better)."""
    report_from: str
    """The first line of the report kept in the page (a regex)."""


NUM = r"([-\d.]+)"
BENCHES = (
    Bench("sim_speed", ("--steps", "200", "--rounds", "2"), "steps/s of a cell in-process and through sim_node",
          (("in-process, two cameras (steps/s)", rf"in-process core, two 128x128 cameras\s+{NUM}", "higher"),
           ("through sim_node / in-process, paired", rf"paired blocks of \d+: client in another process\s+[\d.]+\s+{NUM}",
            "higher")), r"^configuration"),
    Bench("agent_speed", ("--steps", "512", "--rounds", "1", "--cells", "1"), "PPO env steps/s, graph against "
          "in-process", (("PPO through 1 graph cell / in-process, paired",
                          rf"\| 1 \| paired rollouts, graph \(auto\) \| [\d.]+ \| {NUM}", "higher"),
                         ("PPO in-process, paired blocks (steps/s)",
                          rf"\| 1 \| paired rollouts, in-process \(auto\) \| {NUM} \|", "higher")), r"^\| cells"),
    Bench("perception_speed", ("--steps", "60", "--rounds", "2"), "a lockstep step through perception_node against "
          "waiting for the images", (("reward / images, steps/s", rf"ratio reward / images {NUM}", "higher"),),
          r"^sim_node alone"),
    Bench("lockstep_trace", ("--steps", "150"), "where a lockstep step's time goes",
          (("graph step / in-process step", rf"the graph takes {NUM}x the in-process time", "lower"),),
          r"^\| phase|^\| \*\*one step"),
    Bench("cdr_speed", ("--rounds", "3", "--n", "1000"), "hand-written CDR against message objects and rosbags",
          (("per-step messages, cell_base.cdr (us)", rf"(?:cell_base|kuka_cell(?:\.base)?)\.cdr {NUM} us/step", "lower"),
           ("the same with message objects (us)", rf"message objects \+ rclpy serialize {NUM} us/step", "lower"),
           ("the same with rosbags (us)", rf"rosbags {NUM} us/step", "lower")), r"."),
    Bench("spin_speed", ("--block", "200", "--pairs", "16"), "each lockstep node spun by fast_spin against rclpy.spin",
          (("sim_node round trips, fast_spin / rclpy.spin", rf"^sim\s+[\d.]+\s+[\d.]+\s+{NUM}", "higher"),
           ("agent_node round trips, fast_spin / rclpy.spin", rf"^agent\s+[\d.]+\s+[\d.]+\s+{NUM}", "higher"),
           ("perception_node round trips, fast_spin / rclpy.spin", rf"^perception\s+[\d.]+\s+[\d.]+\s+{NUM}",
            "higher")), r"^spin:"),
    Bench("encode_speed", ("--repeats", "100"), "the encoder in-process",
          (("encode one observation (ms)", rf"encode_batch of\s+1:\s+{NUM} ms", "lower"),), r"^encode_batch|^perception"),
    Bench("record_speed", ("--pairs", "400", "--rounds", "2"), "bag_record against a raw subscriber",
          (("bag_record / raw subscriber, pairs/s", rf"bag_record \(\w+\)\s+[\d.]+\s+[\d.]+\s+\d+\s+{NUM}", "higher"),),
          r"^\s+pairs/s"),
    Bench("reset_speed", ("--resets", "40", "--episodes", "10", "--rounds", "2"), "resets that keep the world loaded",
          (("a reset, kept / rebuilt world (time)", rf"reset ms.*kept/rebuilt {NUM}", "lower"),
           ("scripted Pick steps/s, kept / rebuilt world", rf"episode steps/s.*kept/rebuilt {NUM}", "higher")), r"."),
    Bench("stack_speed", ("--rounds", "3"), "stacking two camera images",
          (("stack_channels / np.concatenate (time)", rf"stack_channels\s+[\d.]+ us per stack\s+{NUM}", "lower"),),
          r"."),
    Bench("realtime_soak", ("--seconds", "120"), "the visual loop in realtime at 10 Hz: steps the agent answered",
          (("steps answered while their episode ran (%)", rf"answered \d+ \({NUM}%\)", "higher"),
           ("watchdog holds", rf"watchdog holds {NUM}", "lower")), r"^realtime soak"),
    Bench("worker_start", ("--rounds", "2"), "worker processes' start: the forkserver with the workers' modules "
          "preloaded against a plain one", (("next 3-worker SubprocVecEnv, preloaded / plain (time)",
                                              rf"^next vecenv\s+[\d.]+\s+[\d.]+\s+{NUM}", "lower"),
                                             ("evaluate's 2-worker pool, preloaded / plain (time)",
                                              rf"^eval pool\s+[\d.]+\s+[\d.]+\s+{NUM}", "lower")),
          r"^worker start-up"),
    Bench("render_views", ("--rounds", "2", "--renders", "20", "--png", str(ROOT / "bench" / "out" / "views.png")),
          "the two cameras' render time", (("both cameras, default render (ms)",
                                            rf"\| lowpoly 0\.05 \(default\) \| backdrop \(default\) \|[^|]*\| {NUM} \|",
                                            "lower"),), r"^\|"),
)


def in_repo(text: str) -> str:
    """``text`` with this checkout's paths as the repository's own (the page is kept in the tree)."""
    return text.replace(f"{ROOT}{os.sep}", "")


def run(bench: Bench, tree: Path) -> tuple[str, float]:
    """(stdout, seconds) of one bench run from ``tree`` (its bench script, its package first on the path)."""
    env = dict(os.environ, PYTHONPATH=str(tree) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, str(tree / "bench" / f"{bench.name}.py"), *bench.args], cwd=tree, env=env,
                         capture_output=True, text=True, timeout=1800)
    if out.returncode:
        raise RuntimeError(f"{bench.name} from {tree} exited {out.returncode}:\n{out.stderr[-2000:]}")
    return out.stdout, time.monotonic() - t0


def figures(bench: Bench, text: str) -> list[float | None]:
    found = []
    for _, pattern, _ in bench.figures:
        m = re.search(pattern, text, re.MULTILINE)
        found.append(float(m.group(1)) if m else None)
    return found


def report(bench: Bench, text: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.strip() and ln.strip() != "argv[0]="]
    start = next((i for i, ln in enumerate(lines) if re.search(bench.report_from, ln)), 0)
    return "\n".join(lines[start:start + 30])


def median(values) -> float | None:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def fmt(v: float | None) -> str:
    return "-" if v is None else (f"{v:.2f}" if abs(v) < 100 else f"{v:.0f}")


def page(results: dict, against: Path | None, took: float) -> str:
    head = "| bench | figure | this checkout |" + (" against | this / against |" if against else "")
    rule = "|---|---|---|" + ("---|---|" if against else "")
    lines = ["# Benchmarks", "", "<!-- written by `.venv/bin/python bench/run_all.py`; run it again to refresh -->", "",
             f"Every bench at the size `bench/run_all.py` runs it ({took / 60:.0f} min in all), medians over its "
             "rounds; each compares two ways in the same run, so the ratios hold on any machine, the absolute rates "
             "only on this one (2 vCPUs)." + (f" Beside them the same benches from `{against}`." if against else ""),
             "", head, rule]
    for bench in BENCHES:
        if bench.name not in results:
            continue
        mine, theirs = results[bench.name]["this"], results[bench.name].get("against", [])
        for k, (label, _, better) in enumerate(bench.figures):
            a = median(f[k] for f in mine)
            row = f"| `{bench.name}` | {label} ({better} is better) | {fmt(a)} |"
            if against:
                b = median(f[k] for f in theirs)
                row += f" {fmt(b)} | {fmt(a / b) if a is not None and b else '-'} |"
            lines.append(row)
    lines += ["", "What each bench measures and the end of its report (this checkout, last run):", ""]
    for bench in BENCHES:
        if bench.name in results:
            args = " ".join(in_repo(a) for a in bench.args)
            lines += [f"## `bench/{bench.name}.py {args}`", "", bench.measures + ".", "", "```",
                      in_repo(results[bench.name]["report"]), "```", ""]
    return "\n".join(lines).rstrip() + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", nargs="+", default=None, help="these benches only (names as in bench/)")
    p.add_argument("--against", type=Path, default=None, help="also run each bench from this checkout, in turn")
    p.add_argument("--pairs", type=int, default=1, help="with --against: alternations of the two checkouts")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks.md")
    p.add_argument("--this-out", type=Path, default=None,
                   help="with --against: also write this checkout's figures alone, as a page of their own (e.g. "
                        "docs/benchmarks.md, while --out takes the comparison)")
    o = p.parse_args()
    chosen = [b for b in BENCHES if o.only is None or b.name in o.only]
    results, t0, this_secs = {}, time.monotonic(), 0.0
    for bench in chosen:
        res = results.setdefault(bench.name, {"this": [], "against": []})
        for k in range(o.pairs if o.against else 1):
            order = [("this", ROOT), ("against", o.against.resolve())] if o.against else [("this", ROOT)]
            for side, tree in order if k % 2 == 0 else order[::-1]:
                try:
                    text, secs = run(bench, tree)
                except (RuntimeError, subprocess.TimeoutExpired) as exc:
                    print(f"{bench.name} ({side}) failed: {exc}", flush=True)
                    res["report"] = res.get("report", f"failed: {str(exc)[-1500:]}")
                    res[side].append([None] * len(bench.figures))
                    continue
                res[side].append(figures(bench, text))
                if side == "this":
                    res["report"] = report(bench, text)
                    this_secs += secs
                print(f"{bench.name} ({side}, {secs:.0f} s): " + ", ".join(
                    f"{label} {fmt(v)}" for (label, _, _), v in zip(bench.figures, res[side][-1])), flush=True)
    o.out.parent.mkdir(parents=True, exist_ok=True)
    o.out.write_text(page(results, o.against, time.monotonic() - t0))
    print(f"wrote {o.out}")
    if o.this_out is not None and o.against is not None:
        this = {name: {"this": r["this"], "report": r.get("report", "")} for name, r in results.items()}
        o.this_out.write_text(page(this, None, this_secs))
        print(f"wrote {o.this_out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
