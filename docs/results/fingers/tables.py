"""Print Tables 3.4 and 3.2 (ours beside the thesis) from this folder's ``kuka-cell evaluate --json`` files.

    .venv/bin/python docs/results/fingers/tables.py > docs/results/fingers/tables.md            # session 10, 200 episodes
    .venv/bin/python docs/results/fingers/tables.py 2000 > docs/results/fingers/2000/tables.md  # session 11, 2000
"""
import json
import sys
from pathlib import Path

here = Path(__file__).resolve().parent
sys.path.insert(0, str(here.parents[2]))
from rl_agent.evaluate import breakdown_lines, markdown_table  # noqa: E402

TABLES = {
    "Table 3.4: Pick 3 (trained on a tower of 3), tested on 3, 4 and the row": [
        (here.parent / "pick3-sens-fingers_3on3.json"), (here.parent / "pick3-sens-fingers_tower.json"),
        (here.parent / "pick3-sens-fingers_row.json"), here / "pick3-none-fingers.json",
        here / "pick3-none-fingers_row.json"],
    "Table 3.2: Place 4 (trained on a tower of 4), tested on 3, 4 and 8": [
        here / "place4-rel-sens_no_gr-fingers.json", here / "place4-abs-none-fingers.json"],
}
D = here / "2000"  # session 11: the bundled policies, 2000 episodes per test (eval11.sh)
TABLES_2000 = {
    "Table 3.4: Pick 3 (trained on a tower of 3), tested on 3, 4 and the row, 2000 episodes each": [
        D / "pick3-sens.json", D / "pick3-sens_row.json", D / "pick3-none.json", D / "pick3-none_row.json"],
    "Table 3.2: Place 4 (trained on a tower of 4), tested on 3, 4 and 8, 2000 episodes each": [
        D / "place4-rel-sens_no_gr.json", D / "place4-abs-none.json"],
}
if sys.argv[1:] == ["2000"]:
    TABLES = TABLES_2000
for title, files in TABLES.items():
    results = [r for f in files if f.exists() for r in json.loads(f.read_text())]
    missing = [f.name for f in files if not f.exists()]
    print(f"## {title}\n")
    print("Files: " + ", ".join(f.name for f in files) + (f" (missing: {', '.join(missing)})" if missing else ""))
    print()
    print(markdown_table(results))
    print()
    print(breakdown_lines(results))
    print()
