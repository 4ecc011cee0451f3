"""The shape of the repository, checked: functions a person can hold in their head, the contract's names and QoS
only from cell_base.ros.contract, and a tree that speaks of the product, not of its development history.
(The layers are import-linter's: ``.importlinter``, run by scripts/test.sh; sizes also by ruff.toml.)"""
from __future__ import annotations

import ast
import re
import subprocess
import zipfile
from pathlib import Path

import pytest
from helpers import REPO

from cell_base.ros import contract

PRODUCT = sorted(init.parent for init in REPO.glob("*/__init__.py"))
"""The product's Python packages: every top-level folder with an ``__init__.py`` (setup.py's TOP_LEVEL)."""
MAX_FUNCTION_LINES = 80
MAX_CLASS_LINES = 300
HISTORY = re.compile(r"\bsession[ _-]?\d+|bench_sess" r"ion|\bqueue\d+[a-z]?\b|\bsitting\b|\bthis VM\b", re.IGNORECASE)
UNLINKED_ISSUE = re.compile(r"\bissues? #?\d+\b(?!\]\(https?://|,? \(?https?://)", re.IGNORECASE)
MACHINE_PATH = re.compile(r"(?:^|[^A-Za-z0-9_.~])/(?:work|home|root|farm|Users|mnt)/[A-Za-z0-9_.-]+")
TOPIC_CALLS = {"create_publisher", "create_subscription", "create_client", "create_service", "count_publishers",
               "count_subscribers", "get_publishers_info_by_topic", "get_subscriptions_info_by_topic",
               "resolve_topic_name"}
"""rclpy calls whose topic or service argument must be a name from the contract."""
QOS_BUILDERS = {"QoSProfile", "qos_profile_sensor_data", "qos_profile_system_default", "qos_profile_services_default",
                "qos_profile_parameters", "qos_profile_parameter_events"}


def tracked_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO, capture_output=True, text=True,
                         check=True).stdout.split()
    return [REPO / f for f in out if (REPO / f).is_file()]


def python_files(*roots: Path) -> list[Path]:
    return sorted(p for root in roots for p in root.rglob("*.py") if ".venv" not in p.parts)


def rel(path: Path):
    return path.relative_to(REPO) if path.is_relative_to(REPO) else path.name


def long_definitions(paths, kinds=(ast.FunctionDef, ast.AsyncFunctionDef), limit: int = MAX_FUNCTION_LINES) -> list[str]:
    out = []
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, kinds) and node.end_lineno - node.lineno + 1 > limit:
                out.append(f"{rel(path)}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1})")
    return out


def test_no_function_in_the_product_is_longer_than_80_lines():
    assert long_definitions(python_files(*PRODUCT)) == []


def test_no_class_in_the_product_is_longer_than_300_lines():
    """A class a reader can hold: the nodes, the cells and the tasks are split by what they do."""
    assert long_definitions(python_files(*PRODUCT), (ast.ClassDef,), MAX_CLASS_LINES) == []


def test_the_size_check_sees_a_long_function_and_a_long_class(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    (tmp_path / "big.py").write_text(f"def big():\n{body}\n")
    assert [s.split()[-2] for s in long_definitions([tmp_path / "big.py"])] == ["big"]
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_CLASS_LINES))
    (tmp_path / "wide.py").write_text(f"class Wide:\n{body}\n")
    assert [s.split()[-2] for s in long_definitions([tmp_path / "wide.py"], (ast.ClassDef,), MAX_CLASS_LINES)] == ["Wide"]


# -- the contract's names and QoS ---------------------------------------------------------------------------------
CONTRACT_NAMES = set(contract.TOPICS) | set(contract.SERVICES)


def names_a_contract_topic(text: str) -> bool:
    """Whether ``text`` spells a topic or service of the contract (plain, absolute, or under a namespace)."""
    text = text.strip("/")
    return any(text == n or text.endswith("/" + n) for n in CONTRACT_NAMES) or bool(
        re.search(r"(^|/)(image_raw|camera_info)$|^goal/", text))


def topic_argument_problems(call: ast.Call, name: str) -> list[str]:
    args = call.args[1:2] if name.startswith("create_") else call.args[:1]
    out = []
    for a in args:
        if isinstance(a, ast.Constant) and isinstance(a.value, str) and names_a_contract_topic(a.value):
            out.append(f"topic literal {a.value!r} in {name}")
        elif isinstance(a, ast.JoinedStr):
            pieces = [v.value for v in a.values if isinstance(v, ast.Constant)]
            out += [f"topic spelled in an f-string in {name}" for piece in pieces[-1:] if names_a_contract_topic(piece)]
    return out


def contract_violations(path: Path) -> list[str]:
    """Topic names of the contract spelled as literals (in a topic call, or a camera/goal image name) and QoS
    profiles built outside cell_base.ros.contract."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        where = f"{rel(path)}:{getattr(node, 'lineno', 0)}"
        if isinstance(node, ast.Call):
            name = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
            if name in TOPIC_CALLS:
                out += [f"{where}: {why}" for why in topic_argument_problems(node, name)]
            if name == "QoSProfile":
                out.append(f"{where}: QoS profile built with QoSProfile")
        elif isinstance(node, ast.Name | ast.Attribute):
            ident = node.id if isinstance(node, ast.Name) else node.attr
            if ident in QOS_BUILDERS - {"QoSProfile"}:
                out.append(f"{where}: QoS profile {ident}")
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if re.search(r"(^|/)(image_raw|camera_info)$|^goal/", node.value):
                out.append(f"{where}: camera topic literal {node.value!r}")
    return out


def test_topic_names_and_qos_come_only_from_the_contract():
    files = [p for p in python_files(*PRODUCT, REPO / "test", REPO / "bench", REPO / "launch")
             if p != REPO / "cell_base" / "ros" / "contract.py" and p != Path(__file__).resolve()]
    bad = [v for p in files for v in contract_violations(p)]
    assert bad == [], "\n".join(bad)


@pytest.mark.parametrize("line", [
    'node.create_subscription(CellState, "cell_state", cb, contract.LATCHED)',
    'node.create_publisher(Image, f"{cam}/image_raw", contract.SENSOR)',
    'topic = "goal/camera_xz/image_raw"',
    "qos = QoSProfile(depth=3)",
    "qos = qos_profile_sensor_data",
    'n = node.count_publishers("latent")',
    'node.create_client(ResetCell, f"{ns}/reset")',
    'node.create_subscription(Features, "/old/features", cb, contract.LATCHED)',
])
def test_the_contract_check_sees_a_literal_or_a_profile(tmp_path, line):
    (tmp_path / "bad.py").write_text(line + "\n")
    assert contract_violations(tmp_path / "bad.py"), line


def test_the_contract_check_takes_the_contract_names(tmp_path):
    (tmp_path / "good.py").write_text("node.create_subscription(CellState, contract.CELL_STATE, cb, contract.LATCHED)\n"
                                      "node.create_publisher(Image, contract.camera_topic(cam), contract.SENSOR)\n"
                                      "node.create_client(ResetCell, f'{ns}/{contract.RESET_SERVICE}')\n"
                                      "node.create_publisher(String, 'chatter', contract.RELIABLE)\n")
    assert contract_violations(tmp_path / "good.py") == []
    assert contract.camera_topic("camera_xz") in contract.TOPICS and contract.goal_image_topic("camera") in contract.TOPICS


# -- the product speaks of the product -------------------------------------------------------------------------------
def history_problems(path: Path, text: str) -> list[str]:
    name = rel(path)
    out = [f"{name}: development history {m.group(0)!r}" for m in HISTORY.finditer(text)]
    out += [f"{name}: {m.group(0)!r} without a link" for m in UNLINKED_ISSUE.finditer(text)]
    out += [f"{name}: machine path {m.group(0).strip()!r}" for m in MACHINE_PATH.finditer(text)]
    return out


PRINTABLE_RUN = re.compile(rb"[ -~]{4,}")


def readable(data: bytes) -> str:
    """A file's text, or of a binary file (pickles, tensors) its printable runs, as ``strings`` shows them."""
    if b"\0" not in data[:8192]:
        return data.decode("utf-8", errors="replace")
    return "\n".join(run.decode("ascii") for run in PRINTABLE_RUN.findall(data))


def texts_of(path: Path):
    """(name, text) of a file, and of each member of a zip archive (SB3's model.zip keeps its log folder there;
    a torch checkpoint is a zip of its pickle and its tensors' bytes)."""
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as z:
            for member in z.namelist():
                yield f"{path.name}/{member}", readable(z.read(member))
    else:
        yield path.name, readable(path.read_bytes())


def test_the_tree_holds_no_development_history_and_no_machine_paths():
    bad = []
    for path in tracked_files():
        if path.name == "CHANGELOG.md":  # the changelog is history by design
            continue
        for _, text in texts_of(path):
            bad += history_problems(path, text)
    assert bad == [], "\n".join(bad[:40]) + (f"\n... {len(bad) - 40} more" if len(bad) > 40 else "")


# the samples are spelled in two pieces, so that this file itself holds no history words or machine paths
@pytest.mark.parametrize("text", ["measured in sess" "ion 17", "see bench_sess" "ion5.log", "que" "ue15b.sh",
                                  "as iss" "ue 12 asks", "runs in /wo" "rk/main/runs/x", "at /ho" "me/me/kuka"])
def test_the_history_check_sees_history_words_and_machine_paths(tmp_path, text):
    assert history_problems(tmp_path / "x.md", text)


def test_the_history_check_takes_a_linked_issue_and_relative_paths(tmp_path):
    assert history_problems(tmp_path / "x.md", "see [issue 12](https://example.org/issues/12); runs/demo/x") == []


def test_the_history_check_reads_inside_a_model_zip(tmp_path):
    with zipfile.ZipFile(tmp_path / "model.zip", "w") as z:
        z.writestr("data", '{"tensorboard_log": "/wo' 'rk/main/runs/x/tb"}')
    assert any(history_problems(tmp_path / "model.zip", t) for _, t in texts_of(tmp_path / "model.zip"))


def test_the_history_check_reads_the_strings_of_a_binary_file(tmp_path):
    """A pickle (a torch checkpoint's, a VecNormalize's) is binary, but the paths it keeps are readable."""
    import pickle

    (tmp_path / "stats.pkl").write_bytes(pickle.dumps({"data": "/wo" "rk/main/runs/x", "n": 0}, protocol=4))
    assert b"\0" in (tmp_path / "stats.pkl").read_bytes()
    assert any(history_problems(tmp_path / "stats.pkl", t) for _, t in texts_of(tmp_path / "stats.pkl"))


# -- the design card's layout ------------------------------------------------------------------------------------
CARD_TOP_LEVEL = ("package.xml", "setup.py", "kuka_sim", "perception_vae", "rl_agent", "msg_defs", "test", "README.md")


def test_the_top_level_is_the_design_cards():
    """The card's names stand at the root, and the Python packages there are exactly the ones setup.py installs."""
    assert [name for name in CARD_TOP_LEVEL if not (REPO / name).exists()] == []
    top_level = re.search(r"TOP_LEVEL = \(([^)]*)\)", (REPO / "setup.py").read_text()).group(1)
    assert sorted(re.findall(r'"(\w+)"', top_level)) == [p.name for p in PRODUCT]



def test_the_package_nodes_are_listed_once():
    """setup.py's ``ros2 run`` executables run the modules that cell_base.processes starts, and every start of a
    package node goes through its list (``package_node``), not a module name of its own."""
    from cell_base.processes import NODE_MODULES
    setup = (REPO / "setup.py").read_text()
    assert all(f'"{name}": "{module}:main"' in setup for name, module in NODE_MODULES.items())
    spelled = [f"{rel(p)}" for p in python_files(*PRODUCT, REPO / "bench")
               if p.name != "processes.py" and "NodeSpec(" in p.read_text()]
    assert spelled == []


# -- task and world rules ----------------------------------------------------------------------------------------
SETTINGS_MODULES = ("kuka_sim/config.py", "rl_agent/config.py")
"""Where the settings are parsed: the only modules that may tell tasks and worlds apart by name."""


def name_comparisons(path: Path) -> list[str]:
    """Comparisons of a task or world variable with a task's or world's name (``task == "pick"``): a rule that
    belongs in kuka_sim.config's TASK_RULES or WORLD_RULES."""
    from kuka_sim.config import TASKS, WORLDS

    names = set(WORLDS) | {t for tasks in TASKS.values() for t in tasks}

    def is_name(node) -> bool:
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            return any(is_name(e) for e in node.elts)
        return isinstance(node, ast.Constant) and node.value in names

    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Compare):
            operands = [node.left, *node.comparators]
            if any(is_name(o) for o in operands) and any(
                    not is_name(o) and re.search(r"task|world", ast.unparse(o)) for o in operands):
                out.append(f"{rel(path)}:{node.lineno} {ast.unparse(node)}")
    return out


def test_tasks_and_worlds_are_told_apart_by_their_rules_not_their_names():
    """Outside the settings modules a task's or world's difference is read from TASK_RULES / WORLD_RULES (or the
    task and cell classes), so that each such rule is stated once."""
    paths = [p for p in python_files(*PRODUCT) if str(rel(p)) not in SETTINGS_MODULES]
    assert [c for p in paths for c in name_comparisons(p)] == []


def test_the_name_check_sees_a_comparison_of_a_task_or_world(tmp_path):
    (tmp_path / "m.py").write_text('if cfg.task == "pick" or kw.get("world") in ("kuka",):\n    pass\n'
                                   'if layout == "row" or mode == "pick":\n    pass\n')
    assert [c.split()[0] for c in name_comparisons(tmp_path / "m.py")] == ["m.py:1", "m.py:1"]
