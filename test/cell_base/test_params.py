"""cell_base.params: ``--help`` lists a node's parameters by group, and only those that matter for what the
command line sets (``kuka-cell sim --help --ros-args -p task:=place``)."""
from __future__ import annotations

import re

import pytest

from cell_base.params import config_specs, help_text, set_parameters
from kuka_sim.config import HELP_GROUPS, CellConfig
from kuka_sim.ros.sim_node import SPECS


def _listed(text: str) -> dict[str, str]:
    """Parameter name -> the group heading it is listed under."""
    out, group = {}, ""
    for line in text.splitlines():
        if m := re.fullmatch(r"  (\S.*):", line):
            group = m.group(1)
        elif m := re.match(r"    (\w+) \(", line):
            out[m.group(1)] = group
    return out


def test_sim_help_lists_every_parameter_once_by_group_with_the_cell_first():
    listed = _listed(help_text(SPECS))
    assert sorted(listed) == sorted(s.name for s in SPECS)
    assert list(dict.fromkeys(listed.values()))[:2] == ["the cell", "the node"]
    assert listed["tower_gap"] == "Pick" and listed["relative_radius"] == "Place" and listed["rate_hz"] == "realtime mode"


@pytest.mark.parametrize("args, kept, left_out", [
    (["-p", "task:=place"], {"relative_radius", "place_tolerance", "lam", "sens_meridians"},
     {"tower_gap", "grasp_tolerance", "goal", "reach_distance", "reacher_bounds"}),
    (["-p", "world:=reacher"], {"reacher_bounds", "goal", "image_size", "seed"},
     {"tower_gap", "relative_radius", "lam", "grasp_point", "sens_meridians"}),
    (["-p", "observation_space:=none", "-p", "mode:=lockstep"], {"tower_gap", "lam"},
     {"sens_meridians", "rate_hz", "command_timeout"}),
])
def test_sim_help_for_a_chosen_task_or_world_leaves_out_the_others(args, kept, left_out):
    text = help_text(SPECS, set_parameters(["--ros-args", *args]))
    listed = set(_listed(text))
    assert kept <= listed and not left_out & listed
    assert f"{len(SPECS) - len(listed)} others left out" in text


def test_the_help_groups_must_name_every_field_once():
    groups = HELP_GROUPS[:-1]  # the Reacher's fields in no group
    with pytest.raises(ValueError, match="each of its fields once"):
        config_specs(CellConfig, groups=groups)
    with pytest.raises(ValueError, match="each of its fields once"):
        config_specs(CellConfig, groups=HELP_GROUPS + (("again", (), ("lam",)),))
