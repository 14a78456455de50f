"""Trains examples/dqn_torch.py and the Rust trainer for the same wall-clock budget on
the same core, evaluates both on the same 1,000 scenarios, prints a Markdown table.

    python python/examples/compare_torch_rust.py --minutes 5 \\
        --python /path/to/venv-with-torch-and-airsep/bin/python

The two trainings run one after the other, each pinned to one core with ``taskset -c
CORE``; the load average before each is in the table, since a shared machine changes
throughput. Needs ``target/release/airsep-learner`` (``cargo build --release``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent


def run(cmd, **kw) -> float:
    """Runs cmd (echoed to stderr), fails loudly; returns its wall time in seconds."""
    print("$", " ".join(map(str, cmd)), file=sys.stderr, flush=True)
    start = time.monotonic()
    done = subprocess.run([str(c) for c in cmd], **kw)
    if done.returncode != 0:
        sys.exit(f"{cmd[0]} exited with {done.returncode}")
    return time.monotonic() - start


def load1() -> float:
    """The 1-minute load average."""
    return os.getloadavg()[0]


def train_torch(args, out: Path) -> dict:
    model, stats = out / "torch.bin", out / "torch-stats.json"
    load = load1()
    cmd = ["taskset", "-c", args.core, args.python, HERE / "dqn_torch.py"]
    cmd += ["--minutes", args.minutes, "--seed", args.seed, "--out", model]
    cmd += ["--stats-json", stats]
    wall = run(cmd)
    figures = json.loads(stats.read_text())
    return {**figures, "model": model, "load": load, "process_s": wall}


BUDGET_LINE = re.compile(
    r"budget spent: (\d+) env steps .*?, (\d+) episodes, (\d+) learn steps.*checkpoint (\S+)"
)


def train_rust(args, out: Path) -> dict:
    runs = out / "runs"
    load = load1()
    cmd = ["taskset", "-c", args.core, args.learner, "train", "--run", "rust", "--inline"]
    cmd += ["--seed", args.seed, "--minutes", args.minutes, "--runs-dir", runs]
    wall = run(cmd, stdout=subprocess.PIPE, text=True)
    log = (runs / "rust" / "learner.log").read_text()
    found = BUDGET_LINE.findall(log)
    if not found:
        sys.exit(f"no 'budget spent' line in {runs / 'rust' / 'learner.log'}")
    env_steps, episodes, learn_steps, ckpt = found[-1]
    # learner.csv's time_s is the trainer's own clock, as the torch script's wall_s.
    rows = (runs / "rust" / "learner.csv").read_text().splitlines()
    header = rows[0].split(",")
    train_s = float(args.minutes) * 60.0
    if len(rows) > 1:
        last = dict(zip(header, rows[-1].split(",")))
        if int(last["env_steps"]) == int(env_steps):
            train_s = float(last["time_s"])
    return {
        "env_steps": int(env_steps),
        "learn_steps": int(learn_steps),
        "episodes": int(episodes),
        "wall_s": train_s,
        "env_steps_per_s": int(env_steps) / train_s,
        "learn_steps_per_s": int(learn_steps) / train_s,
        "model": Path(ckpt),
        "load": load,
        "process_s": wall,
    }


def evaluate(args, model: Path, out: Path, name: str) -> dict:
    report = out / f"eval-{name}.json"
    cmd = [args.learner, "eval", "--policy", "dqn", "--checkpoint", model]
    cmd += ["--episodes", args.episodes, "--seed", 1, "--json", report]
    run(cmd, stdout=subprocess.DEVNULL)
    return json.loads(report.read_text())["metrics"]


def table(rows) -> str:
    lines = [
        "| trainer | success % | arrived | exited | turns | reward | env steps | "
        "env steps/s | learn steps | learn steps/s | load avg |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, fig, met in rows:
        lines.append(
            f"| {name} | {met['success_rate_pct']:.1f} | {met['arrived']:.2f} | "
            f"{met['exited']:.2f} | {met['turns']:.1f} | {met['reward']:.2f} | "
            f"{fig['env_steps']:,} | {fig['env_steps_per_s']:,.0f} | "
            f"{fig['learn_steps']:,} | {fig['learn_steps_per_s']:,.0f} | {fig['load']:.1f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", default="5", help="training budget of each (minutes)")
    parser.add_argument("--seed", default="0", help="training seed of both")
    parser.add_argument("--episodes", default="1000", help="evaluation episodes (seeds 1..)")
    parser.add_argument("--core", default="0", help="the CPU both are pinned to")
    parser.add_argument("--python", default=sys.executable, help="Python with torch + airsep")
    parser.add_argument(
        "--learner", default=str(REPO / "target" / "release" / "airsep-learner")
    )
    parser.add_argument("--out", default=str(REPO / "target" / "compare-torch"))
    parser.add_argument(
        "--table", metavar="SUMMARY", help="only reprint the table of a summary.json this wrote"
    )
    args = parser.parse_args()
    if args.table:
        summary = json.loads(Path(args.table).read_text())
        print(table([(name, r["train"], r["eval"]) for name, r in summary.items()]))
        return
    out = Path(args.out)
    if (out / "runs" / "rust").exists():
        sys.exit(f"{out / 'runs' / 'rust'} exists: remove it or give another --out")
    out.mkdir(parents=True, exist_ok=True)
    if not Path(args.learner).is_file():
        sys.exit(f"--learner {args.learner}: no such file (cargo build --release)")

    torch_fig = train_torch(args, out)
    rust_fig = train_rust(args, out)
    torch_eval = evaluate(args, torch_fig["model"], out, "torch")
    rust_eval = evaluate(args, rust_fig["model"], out, "rust")
    rows = [
        ("PyTorch (examples/dqn_torch.py)", torch_fig, torch_eval),
        ("Rust (airsep-learner train --inline)", rust_fig, rust_eval),
    ]
    print(table(rows))
    summary = {name: {"train": fig, "eval": met} for name, fig, met in rows}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=str) + "\n")


if __name__ == "__main__":
    main()
