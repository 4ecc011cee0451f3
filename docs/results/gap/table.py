"""Write docs/results/gap/tables.md from the evaluate --json files beside this script (rl_agent.evaluate's
markdown: ours beside the thesis's row for its own, adjacent, tower).

    .venv/bin/python docs/results/gap/table.py
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))

from rl_agent.evaluate import breakdown_lines, markdown_table  # noqa: E402

GROUPS = [
    ("Trained on a 3 cm gap (200k env steps, reduced budget), tested on 3 cm", "pick3-{obs}-gap3_{layout}_at0.03.json"),
    ("The same policies tested on the thesis's 4 mm gap", "pick3-{obs}-gap3_{layout}_at0.004.json"),
    ("The bundled policies (trained on 4 mm: sens 540k env steps, none 81k) tested on 3 cm",
     "bundled-pick3-{obs}_{layout}_at0.03.json"),
    ("sens with λ = 1/25 (eq. 3.8), trained and tested on 3 cm (200k env steps, reduced budget)",
     "pick3-{obs}-gap3-lam0.04_{layout}_at0.03.json"),
    ("sens with λ = 1/25, trained and tested on 3 cm (600k env steps, reduced budget)",
     "pick3-{obs}-gap3-lam0.04-600k_{layout}_at0.03.json"),
    ("sens with a λ curriculum (0 for 150k env steps, rising to 1/25 over 150k, 1/25 for the last 100k), trained on "
     "3 cm (400k env steps, reduced budget), tested on 3 cm", "pick3-{obs}-gap3-lam0.04-curriculum-400k_{layout}_at0.03.json"),
    ("The same λ-curriculum policy tested on the thesis's 4 mm gap",
     "pick3-{obs}-gap3-lam0.04-curriculum-400k_{layout}_at0.004.json"),
]


def main() -> None:
    out = ["# Pick with the tower 3 cm from the goal block: tables", "",
           "Made by `.venv/bin/python docs/results/gap/table.py` from the `evaluate --json` files here "
           "(commands: `queue.sh`, `bundled.sh`, `queue_lam.sh`, `queue_lam600k.sh`, `queue_lam_curriculum.sh`, `scripted.md`). "
           "500 episodes per row, evaluation seed 0, "
           "deterministic actions; λ = 0 unless a section says otherwise.", ""]
    for title, pattern in GROUPS:
        results = []
        for obs in ("sens", "none"):
            for layout in ("tower", "row"):
                f = HERE / pattern.format(obs=obs, layout=layout)
                if f.exists():
                    results += json.loads(f.read_text())
        if not results:
            continue
        out += [f"## {title}", "", markdown_table(results), "", breakdown_lines(results), ""]
    scripted = []
    for gap in ("0.03", "0.004"):
        for layout in ("tower", "row"):
            f = HERE / f"scripted_{layout}_at{gap}.json"
            if f.exists():
                scripted += json.loads(f.read_text())
    if scripted:
        out += ["## The scripted baseline (straight down, fingers on a diagonal) on 3 cm and on 4 mm", "",
                markdown_table(scripted), ""]
    (HERE / "tables.md").write_text("\n".join(out))
    print(f"wrote {HERE / 'tables.md'}")


if __name__ == "__main__":
    main()
