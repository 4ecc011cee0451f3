"""kuka-cell results: the results pages come from the bundled models' cards and the kept outputs, beside the thesis."""
from __future__ import annotations

import json
import re
import shutil

from helpers import REPO

from cell_base.cards import commands_text
from rl_agent.bundled_models import MODELS
from thesis_harness import results


def test_the_pages_give_every_bundled_row_beside_the_thesis_and_the_commands(tmp_path):
    assert results.main(["--out", str(tmp_path)]) == 0
    ch3, ch4 = (tmp_path / "chapter3.md").read_text(), (tmp_path / "chapter4.md").read_text()
    for name in results.PICK + results.PLACE:
        card = json.loads((MODELS / name / "card.json").read_text())
        assert f"### {name}" in ch3 and commands_text(card["command"]) in ch3
        assert f"evaluated by {commands_text(card['evaluation']['command'])}" in ch3
        if card.get("selected"):  # a selected checkpoint says so, and of what run
            assert f"`kuka-cell select-policy` chose from {card['selected']['candidates']} of a" in ch3
        for row in card["evaluation"]["rows"]:
            assert f"| {row['name']} |" in ch3 and f"{row['success_rate']:.4f}" in ch3
    assert ch3.count("| thesis |") == 12  # each of our 12 rows has the thesis's beside it (or "not reported")
    assert "kuka-reach-latent" in ch4 and "reacher-reach-latent" in ch4 and "held-out reconstruction MSE" in ch4
    assert "Not kept here" in ch3  # no kept Table 3.5 output in this folder: the page says so
    # the training times beside Tables 3.1, 3.3 and 4.1, from the cards
    for page, table, name, thesis in ((ch3, "3.3", "pick3-sens", "2h 1m 12s"), (ch3, "3.1", "place4-abs-none",
                                                                                "42m 39s"),
                                      (ch4, "4.1", "kuka-reach-latent", "1h 10m 19s")):
        card = json.loads((MODELS / name / "card.json").read_text())
        row = next((line for line in page.splitlines() if line.startswith(f"| {name} |")), "")
        assert f"thesis, Table {table}" in page and row.endswith(f"| {thesis} |"), row
        assert f"| {results.duration(card['train_seconds'])} |" in row and f"{card['env_steps']:,}" in row, row


def test_a_kept_reproduce_output_and_its_figure_go_into_the_page(tmp_path):
    kept = tmp_path / "chapter3" / "table-3.5"
    kept.mkdir(parents=True)
    (kept / "table.md").write_text("# table-3.5, budget small (reduced)\n\nCommand: `kuka-cell reproduce table-3.5`\n"
                                   "| test | x |\n|---|---|\n| pick 3 on 3 | 1 |\n")
    shutil.copy(REPO / "docs" / "figures" / "camera_views.png", kept / "curves.png")
    results.main(["--out", str(tmp_path)])
    page = (tmp_path / "chapter3.md").read_text()
    assert "Command: `kuka-cell reproduce table-3.5`" in page and "![curves.png](chapter3/table-3.5/curves.png)" in page
    assert "# table-3.5, budget small" not in page  # its own title gives way to the page's section


def test_the_committed_pages_are_what_the_command_writes_today(tmp_path):
    """docs/results is regenerated, never edited: the committed pages equal a fresh run over the same inputs."""
    shutil.copytree(REPO / "docs" / "results", tmp_path / "results")
    results.main(["--out", str(tmp_path / "results")])
    for page in results.PAGES:
        assert (tmp_path / "results" / page).read_text() == (REPO / "docs" / "results" / page).read_text(), page


def test_kept_latent_seeds_name_how_each_seed_was_trained(tmp_path):
    """chapter4/seeds-reacher: each run of the kept seeds.json with its budget line, then what evaluate printed."""
    kept = tmp_path / "chapter4" / "seeds-reacher"
    kept.mkdir(parents=True)
    runs = ["rl_agent/models/reacher-reach-latent", "rl_agent/models/reacher-reach-latent-s2"]
    (kept / "seeds.json").write_text(json.dumps({"across_seeds": [{"policies": runs}]}))
    (kept / "table.md").write_text("Command: `kuka-cell evaluate A B --across-seeds`\n\n| world | x |\n")
    results.main(["--out", str(tmp_path)])
    page = (tmp_path / "chapter4.md").read_text()
    for run in runs:
        card = json.loads((REPO / run / "card.json").read_text())
        assert f"- `{run}`: {card['env_steps']:,} env steps (reduced budget), seed {card['seed']}" in page
    assert "Command: `kuka-cell evaluate A B --across-seeds`" in page


def test_a_command_chain_is_written_as_commands_that_can_be_pasted():
    """Two evaluation commands, a training and its resumptions: each its own inline code, never joined by ';'."""
    assert commands_text(["kuka-cell evaluate a --layouts tower", "kuka-cell evaluate a --layouts row"]) == \
        "`kuka-cell evaluate a --layouts tower` and `kuka-cell evaluate a --layouts row`"
    assert commands_text("kuka-cell train-agent --out r ; resumed by: kuka-cell train-agent --resume r") == \
        "`kuka-cell train-agent --out r`, resumed by `kuka-cell train-agent --resume r`"
    pages = "".join((REPO / "docs" / "results" / f"chapter{n}.md").read_text() for n in (3, 4))
    assert not [c for c in re.findall(r"`(kuka-cell [^`]*)`", pages) if ";" in c]
