"""Copy a feature-policy run into rl_agent/models/NAME with its card and the evaluation rows it was given.

    .venv/bin/python docs/results/bundle_policy.py RUN NAME "EVALUATE COMMANDS" ROWS.json [ROWS.json ...] [--note TEXT]

ROWS.json are ``kuka-cell evaluate --json`` outputs of this run; their rows become the card's evaluation
(card.json and card.md, written by rl_agent.train.write_card), with the commands that made them.
"""
import argparse
import json
import shutil
import sys
from pathlib import Path

root = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(root))
from rl_agent.train import write_card  # noqa: E402

p = argparse.ArgumentParser()
p.add_argument("run", type=Path)
p.add_argument("name")
p.add_argument("command", help="the evaluate command lines that made the rows")
p.add_argument("rows", type=Path, nargs="+")
p.add_argument("--note", default="")
opts = p.parse_args()
card = json.loads((opts.run / "card.json").read_text())
rows = []
for f in opts.rows:
    for r in json.loads(f.read_text()):
        if Path(r["policy"]).resolve() not in (opts.run.resolve(), (opts.run / "model.zip").resolve()):
            sys.exit(f"{f} holds rows of {r['policy']}, not of {opts.run}")
        rows.append(r["row"])
out = root / "rl_agent" / "models" / opts.name
if out.exists():
    shutil.rmtree(out)
out.mkdir(parents=True)
for f in ("model.zip", "normalization.npz", "config.json"):
    shutil.copy2(opts.run / f, out / f)
card["evaluation"] = {"command": opts.command, "rows": rows}
card["bundled_from"] = str(opts.run)
if opts.note:
    card["note"] = opts.note
else:
    card.pop("note", None)
write_card(out, card)
print(f"bundled {opts.run} as {out} ({sum((out / f).stat().st_size for f in ('model.zip', 'normalization.npz'))} bytes)")
