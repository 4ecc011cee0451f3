"""Put the 2000-episode evaluation rows of eval11.sh (this folder's JSONs) into the bundled policies' cards.

    .venv/bin/python docs/results/fingers/2000/cards.py

Each card's ``evaluation`` becomes these rows and the commands that made them (card.json and card.md are
written by rl_agent.train.write_card); the rest of the card is unchanged.
"""
import json
import sys
from pathlib import Path

here = Path(__file__).resolve().parent
root = here.parents[3]
sys.path.insert(0, str(root))
from rl_agent.train import write_card  # noqa: E402

COMMAND = ("kuka-cell evaluate rl_agent/models/{name} {tests} --episodes 2000 --workers 2 "
           "(docs/results/fingers/eval11.sh, session 11; results docs/results/fingers/2000/{name}*.json)")
TESTS = {"pick3-sens": "--heights 3 4 --layouts tower; --heights 3 --layouts row",
         "pick3-none": "--heights 3 4 --layouts tower; --heights 3 --layouts row",
         "place4-rel-sens_no_gr": "--heights 3 4 8", "place4-abs-none": "--heights 3 4 8"}
for name, tests in TESTS.items():
    model = root / "rl_agent" / "models" / name
    rows = []
    for f in sorted(here.glob(f"{name}*.json"), key=lambda p: p.name):
        for r in json.loads(f.read_text()):
            if Path(r["policy"]).resolve() != model.resolve():
                sys.exit(f"{f} holds rows of {r['policy']}, not of {model}")
            rows.append(r["row"])
    card = json.loads((model / "card.json").read_text())
    card["evaluation"] = {"command": COMMAND.format(name=name, tests=tests), "rows": rows}
    write_card(model, card)
    print(f"{name}: {len(rows)} rows ({', '.join(r['name'] for r in rows)})")
