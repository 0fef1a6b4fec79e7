"""The architecture's promises: outcomes as before, messages that match their schemas, names only in the
task data, one table of verbs."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from hsim.failures import FailureKind
from hsim.loop import RunConfig, run_episodes

from .conftest import NUT_SCENE, REPO

GOLDEN = REPO / "tests" / "data" / "golden_outcomes.json"
CODE_DIRS = ("hsim", "controllers", "perception")


# -- a refactor changes no outcome ------------------------------------------------------


def _golden_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("golden_outcomes", REPO / "benchmarks" / "golden_outcomes.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.parametrize("name", ["oracle", "seanet"])
def test_first_golden_seeds_reproduce_exactly(name) -> None:
    """Per-seed success, failure kind and simulated time of the first 10 seeds of each golden run (SEA Net's
    two keypoint_off failures among them), made from the file's settings; `python
    benchmarks/golden_outcomes.py` checks all 200 seeds. In this process (one worker): no worker processes
    to start, and under `pytest -n auto` the test processes already fill the cores."""
    want, got = _golden_module().run_golden(name, first=10, workers=1)
    assert len(want) == 10
    assert name == "oracle" or {e["failure_kind"] for e in want.values()} > {None}
    assert got == want, {s: (want[s], got.get(s)) for s in want if want[s] != got.get(s)}


def test_torch_here_runs_the_kernels_the_golden_outcomes_were_recorded_with() -> None:
    """tests/conftest.py sets ATEN_CPU_CAPABILITY from the golden file before torch is imported (SEA Net's
    simulated times differ with AVX-512 kernels)."""
    import platform

    import torch

    expected = json.loads(GOLDEN.read_text())["settings"]["cpu_capability"]
    assert platform.machine() not in ("x86_64", "AMD64") or torch.backends.cpu.get_cpu_capability().lower() == expected


def test_every_rerecorded_golden_seed_has_its_reason() -> None:
    data = json.loads(GOLDEN.read_text())
    assert {"scene", "inference_threads", "command"} <= set(data["settings"])
    for row in data["rerecorded"]:
        assert row["run"] in data["runs"] and str(row["seed"]) in data["runs"][row["run"]]["episodes"]
        assert row["was"] != row["now"] and len(row["reason"]) > 20
        assert data["runs"][row["run"]]["episodes"][str(row["seed"])] == row["now"] or any(
            later["run"] == row["run"] and later["seed"] == row["seed"] for later in data["rerecorded"]
            if later is not row)


def test_golden_failure_kinds_are_known_identifiers() -> None:
    kinds = {FailureKind(e["failure_kind"]) for run in json.loads(GOLDEN.read_text())["runs"].values()
             for e in run["episodes"].values() if e["failure_kind"]}
    assert kinds <= set(FailureKind)


# -- every logged message validates against its generated schema --------------------------


@pytest.fixture(scope="module")
def demo_episode(plain_demo_dir) -> Path:
    """A real demonstration episode (it logs every topic, /hsim/label included)."""
    return plain_demo_dir / "episode_3.mcap"


@pytest.mark.slow
def test_every_message_of_a_real_episode_validates_against_its_schema(demo_episode) -> None:
    from jsonschema import Draft202012Validator
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    from hsim.log.messages import MESSAGE_OF_TOPIC
    from hsim.schema import json_schema

    factory = DecoderFactory()
    seen: dict[str, int] = {}
    validators: dict[int, Draft202012Validator] = {}
    with open(demo_episode, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.message_encoding == "protobuf":
                assert schema.name.startswith("foxglove."), schema.name
                factory.decoder_for("protobuf", schema)(message.data)  # decodes with Foxglove's schema
                continue
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            logged = json.loads(schema.data)
            assert logged == json_schema(MESSAGE_OF_TOPIC[channel.topic])  # the schema is the dataclass's
            v = validators.setdefault(schema.id, Draft202012Validator(logged))
            errors = list(v.iter_errors(json.loads(message.data)))
            assert not errors, (channel.topic, errors[0].message)
    assert set(MESSAGE_OF_TOPIC) <= set(seen), sorted(seen)
    assert {"/tf", "/joint_states"} <= set(seen) and any(t.endswith("/calibration") for t in seen)


@pytest.mark.slow
def test_reader_returns_the_message_dataclasses(demo_episode) -> None:
    from hsim.log.messages import DecisionMessage, EpisodeMessage, EventMessage, LabelMessage
    from hsim.log.reader import read_episode

    log = read_episode(demo_episode, decode_images=False)
    assert log.decisions and all(isinstance(r.message, DecisionMessage) for r in log.decisions)
    assert log.events and all(isinstance(r.message, EventMessage) for r in log.events)
    assert log.labels and all(isinstance(r.message, LabelMessage) for r in log.labels)
    assert isinstance(log.outcome, EpisodeMessage) and log.outcome.success and log.outcome.failure_kind is None


def test_schema_rejects_a_message_that_drifted() -> None:
    """The generated schema is strict about types: a decision whose target is a bare triple (the old drift) fails."""
    from jsonschema import Draft202012Validator

    from hsim.log.messages import DecisionMessage
    from hsim.schema import json_schema, to_jsonable

    good = DecisionMessage(sub_task="pick", sub_task_index=0, camera="c", labels=["a"], pixels_uv=[[1.0, None]],
                           all_pixels_uv={"a": [1.0, None]}, confidence=1.0, class_probs=None,
                           target_world_m={"a": [0.1, 0.2, 0.3]})
    v = Draft202012Validator(json_schema(DecisionMessage))
    assert not list(v.iter_errors(to_jsonable(good)))
    bad = dict(to_jsonable(good), target_world_m=[0.1, 0.2, 0.3])
    assert list(v.iter_errors(bad))
    assert list(v.iter_errors({k: x for k, x in to_jsonable(good).items() if k != "sub_task"}))


# -- robosuite's names and the success constants live in the task data ------------------------


def _task_names() -> set[str]:
    """Every MJCF name the nut assembly task data holds (robosuite's: with a capital, digit or underscore)."""
    raw = json.loads((REPO / "scenes" / "nut_assembly.task.json").read_text())
    names: set[str] = set()

    def walk(x: object) -> None:
        if isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)
        elif isinstance(x, str) and " " not in x and re.search(r"[A-Z0-9_]", x):
            names.add(x)

    walk({k: v for k, v in raw.items() if k not in ("name", "description")})
    names.discard(raw["success"]["rule"])  # the rule's name is its module's, not robosuite's
    return names


def _code_strings(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every string constant in a module that is not a docstring."""
    tree = ast.parse(path.read_text())
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                  and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    return [(n.lineno, n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docstrings]


def _modules() -> list[Path]:
    return sorted(p for d in CODE_DIRS for p in (REPO / d).rglob("*.py"))


def test_robosuite_names_appear_only_in_the_task_data() -> None:
    names = _task_names()
    assert {"SquareNut_main", "peg1", "robot0_joint1", "gripper0_right_grip_site", "hsim_perception"} <= names
    pattern = re.compile(r"(?<![A-Za-z0-9_])(" + "|".join(map(re.escape, sorted(names, key=len, reverse=True)))
                         + r")(?![A-Za-z0-9_])")
    found = [f"{p.relative_to(REPO)}:{line}: {m.group(1)}" for p in _modules() for line, text in _code_strings(p)
             for m in [pattern.search(text)] if m]
    assert not found, found


def test_success_constants_are_read_only_by_their_rule() -> None:
    from hsim.success.objects_on_targets import ObjectsOnTargets

    constants = {"xy_tolerance_m", "max_height_above_table_m", "reach_scale_per_m", "max_reach_reward"}
    assert constants <= set(ObjectsOnTargets.__dataclass_fields__)
    # each rule module reads its own constants (a rule that shares a name, like the reach term, reads its own)
    rule_modules = {p for p in (REPO / "hsim" / "success").glob("*.py") if p.name not in ("__init__.py", "base.py")}
    found = [f"{p.relative_to(REPO)}:{n.lineno}: {n.attr}" for p in _modules() if p not in rule_modules
             for n in ast.walk(ast.parse(p.read_text())) if isinstance(n, ast.Attribute) and n.attr in constants]
    assert not found, found
    values = {float(v) for k, v in json.loads((REPO / "scenes" / "nut_assembly.task.json").read_text())["success"].items()
              if k in constants}
    loop_like = [p for d in ("loop", "log", "policies", "cli", "actions") for p in (REPO / "hsim" / d).rglob("*.py")]
    literals = [f"{p.relative_to(REPO)}:{n.lineno}: {n.value}" for p in loop_like for n in ast.walk(ast.parse(p.read_text()))
                if isinstance(n, ast.Constant) and isinstance(n.value, float) and n.value in values - {10.0}]
    assert not literals, literals


# -- one static table of verbs ------------------------------------------------------------------


def test_help_lists_every_verb_of_the_table() -> None:
    from hsim.cli import VERBS

    proc = subprocess.run([sys.executable, "-m", "hsim", "--help"], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0
    for verb, module in VERBS.items():
        assert re.search(rf"^\s+{verb}\b", proc.stdout, re.M), verb
        assert module.HELP.split()[0] in proc.stdout
    assert set(VERBS) == {p.stem for p in (REPO / "hsim" / "cli").glob("*.py")} - {"__init__", "args"}


def test_a_verb_that_fails_to_import_is_an_error() -> None:
    """A broken verb module stops the CLI with its ImportError: it is never silently left out."""
    script = "import sys; sys.modules['hsim.cli.train'] = None\nfrom hsim.cli import main\n"
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode != 0 and "hsim.cli.train" in proc.stderr


def test_the_command_line_starts_without_torch() -> None:
    """Building every verb's parser (what `hsim --help` and each verb do before their work) imports no torch:
    a verb that needs it (train, a SEA Net run) imports it inside its run."""
    script = ("import sys\nfrom hsim.cli import build_parser\nbuild_parser().parse_args(['run', 'x.xml'])\n"
              "heavy = sorted(m for m in ('torch', 'ray') if m in sys.modules)\nprint(heavy)\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=REPO, check=True)
    assert proc.stdout.strip() == "[]", proc.stdout


def test_flags_are_derived_from_the_config() -> None:
    """Every RunConfig field a user may set is a flag of `hsim run`, with the config's default and docs."""
    import argparse
    import dataclasses

    from hsim.cli import run as run_verb
    from hsim.cli.args import config_from_args
    from hsim.loop.ray_cluster import RayConfig

    parser = argparse.ArgumentParser()
    run_verb.add_parser(parser.add_subparsers())
    args = parser.parse_args(["run", str(NUT_SCENE)])
    assert config_from_args(RunConfig, args) == RunConfig(scene=NUT_SCENE)
    args = parser.parse_args(["run", str(NUT_SCENE), "--episodes", "3", "--no-gate", "--log-inline", "--out", "x"])
    c = config_from_args(RunConfig, args)
    assert (c.episodes, c.gate_by_grasp, c.log_process, c.out_dir) == (3, False, False, Path("x"))
    cli_fields = {f.name for f in dataclasses.fields(RunConfig) if f.metadata.get("cli", True)}
    cli_fields |= {f.name for f in dataclasses.fields(RayConfig)}  # RunConfig.ray's own flags (--ray ...)
    assert cli_fields == {k.removeprefix("cfg_") for k in vars(args) if k.startswith("cfg_")}


# -- extension points are declared data, not names compared --------------------------------

def _name_tables() -> tuple[set[str], dict[str, set[Path]]]:
    """Every primitive's, perception model's and perception's name, and the modules that hold their tables
    (where a name may be compared: each row's own module)."""
    from hsim.actions import ACTIONS
    from hsim.policies.registry import POLICIES
    from perception.networks.models import MODELS

    names = set(ACTIONS) | set(MODELS) | set(POLICIES)
    tables = {REPO / "hsim" / "actions" / "__init__.py", REPO / "hsim" / "policies" / "registry.py",
              REPO / "perception" / "models.py"}
    return names, {n: tables for n in names}


def _compared_literals(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, value) of every string literal that is an operand of ``==``, ``!=``, ``in``, ``not in`` (alone or in
    a tuple, list or set), or a ``match`` case."""
    out: list[tuple[int, str]] = []

    def literals(node: ast.AST) -> list[str]:
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            return [node.value]
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            return [v for e in node.elts for v in literals(e)]
        return []

    for n in ast.walk(tree):
        if isinstance(n, ast.Compare) and all(isinstance(op, (ast.Eq, ast.NotEq, ast.In, ast.NotIn)) for op in n.ops):
            out += [(n.lineno, v) for side in (n.left, *n.comparators) for v in literals(side)]
        elif isinstance(n, ast.MatchValue):
            out += [(n.lineno, v) for v in literals(n.value)]
    return out


def test_no_code_compares_a_primitive_or_model_name_outside_its_table() -> None:
    names, allowed = _name_tables()
    assert {"pick", "place", "pick_upright", "sea_net", "transporter", "seanet", "oracle"} <= names
    found = [f"{p.relative_to(REPO)}:{line}: {value!r}" for p in _modules()
             for line, value in _compared_literals(ast.parse(p.read_text()))
             if value in names and p not in allowed[value]]
    assert not found, found


def test_the_comparison_check_sees_every_form() -> None:
    """The check above would catch each way of comparing a name (a check that could fail)."""
    tree = ast.parse("a == 'pick'\n'place' != b\nc in ('x', 'oracle')\nmatch d:\n    case 'sea_net': pass\n")
    assert sorted(v for _, v in _compared_literals(tree)) == ["oracle", "pick", "place", "sea_net", "x"]
    assert _compared_literals(ast.parse("ACTIONS['pick']\nf(model='seanet')\n")) == []


# -- the layers: every import goes down ------------------------------------------------------

#: The packages from the bottom up. A module may import its own package (entry) and any entry of a lower layer,
#: never a higher one nor a sibling of its own layer. A module belongs to its longest entry ("hsim" is the root
#: module alone: every subpackage has an entry of its own).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("hsim.errors", "hsim.version"),  # what every layer may raise and record
    ("hsim.failures", "hsim.schema", "hsim.outputs", "hsim.signals"),  # outcomes, JSON schemas, output paths, stops
    ("controllers",),  # arm kinematics and motion; no cameras, torch or MCAP
    ("perception",),  # its lazy front door
    ("perception.geometry",),
    ("perception.data",),
    ("perception.networks",),
    ("perception.learning",),
    ("perception.policies",),
    ("perception.studies",),
    ("hsim.success",),  # the success rules
    ("hsim.world",),  # the task and its world as data, ground truth
    ("hsim.actions",),  # the primitives, the sub-task order, the reach test
    ("hsim.scene",),  # a compiled scene, validated, and its camera
    ("hsim.log", "hsim.policies"),
    ("hsim.loop",),
    ("hsim.envs", "hsim.demos"),
    ("hsim.export", "hsim.tools"),
    ("hsim.cli",),  # the command line: one module per verb
    ("hsim", "hsim.__main__"),  # the package's front door (Gymnasium ids) and ``python -m hsim``
)


def _module_name(path: Path, root: Path = REPO) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _import_graph(root: Path = REPO) -> dict[str, set[str]]:
    """module -> the project modules it imports (every import statement, in a function or not, type-only too)."""
    paths = {_module_name(p, root): p for d in CODE_DIRS for p in sorted((root / d).rglob("*.py"))}
    graph: dict[str, set[str]] = {}
    for name, path in paths.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                found = [f"{base}.{a.name}" for a in node.names] + [base]
            else:
                continue
            for target in found:
                while target and target not in paths:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    targets.add(target)
        graph[name] = targets
    return graph


def _layer_of(module: str) -> tuple[int, str]:
    """(layer index, entry) of the longest entry that holds ``module``."""
    best = max(((i, e) for i, layer in enumerate(LAYERS) for e in layer if module == e or module.startswith(e + ".")),
               key=lambda ie: len(ie[1]), default=None)
    assert best is not None, f"{module} is in no layer of LAYERS"
    return best


def _upward_imports(graph: dict[str, set[str]]) -> list[str]:
    wrong = []
    for module, targets in graph.items():
        (i, entry) = _layer_of(module)
        for target in targets:
            (j, other) = _layer_of(target)
            if other != entry and j >= i:
                wrong.append(f"{module} ({entry}, layer {i}) imports {target} ({other}, layer {j})")
    return sorted(wrong)


def test_every_import_goes_down_the_layer_table() -> None:
    graph = _import_graph()
    assert len(graph) > 100
    wrong = _upward_imports(graph)
    assert not wrong, "\n".join(wrong)


def test_the_import_graph_has_no_cycles() -> None:
    graph = _import_graph()
    state: dict[str, int] = {}  # 1: on the path, 2: done

    def visit(module: str, path: list[str]) -> list[str] | None:
        state[module] = 1
        for target in sorted(graph.get(module, ())):
            if state.get(target) == 1:
                return path + [module, target]
            if target not in state:
                cycle = visit(target, path + [module])
                if cycle:
                    return cycle
        state[module] = 2
        return None

    for module in sorted(graph):
        if module not in state:
            cycle = visit(module, [])
            assert cycle is None, " -> ".join(cycle[cycle.index(cycle[-1]):])


def test_the_layer_checks_see_an_import_that_goes_up(tmp_path) -> None:
    """The checks above read a function's import, a relative one and a type-only one, and name the module."""
    files = {"hsim/__init__.py": "", "hsim/loop/__init__.py": "", "hsim/cli/__init__.py": "", "hsim/cli/args.py": "",
             "hsim/world/__init__.py": "", "hsim/world/task.py": "from ..loop import x\n",
             "hsim/loop/x.py": "def f():\n    from hsim.cli.args import g\n",
             "controllers/__init__.py": "", "perception/__init__.py": "",
             "controllers/a.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import hsim.world.task\n"}
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    graph = _import_graph(tmp_path)
    assert graph["hsim.loop.x"] == {"hsim.cli.args"} and graph["hsim.world.task"] == {"hsim.loop", "hsim.loop.x"}
    assert [w.split(" (")[0] for w in _upward_imports(graph)] == ["controllers.a", "hsim.loop.x", "hsim.world.task",
                                                                  "hsim.world.task"]


# -- modules a newcomer can read -----------------------------------------------------------

MAX_MODULE_LINES, MAX_FUNCTION_LINES, MAX_PARAMETERS = 600, 80, 8


def _too_big(path: Path, root: Path = REPO) -> list[str]:
    """What in one module is over the limits: its lines, a function's lines (decorators aside, docstring in), a
    function's parameters (``self`` / ``cls`` aside, keyword-only ones counted)."""
    text = path.read_text()
    where = path.relative_to(root)
    out = [f"{where}: {text.count(chr(10))} lines"] if text.count("\n") > MAX_MODULE_LINES else []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            lines = node.end_lineno - node.lineno + 1
            a = node.args
            params = [p.arg for p in (*a.posonlyargs, *a.args, *a.kwonlyargs)]
            n = len(params) - (1 if params and params[0] in ("self", "cls") else 0)
            if lines > MAX_FUNCTION_LINES:
                out.append(f"{where}:{node.lineno} {node.name}: {lines} lines")
            if n > MAX_PARAMETERS:
                out.append(f"{where}:{node.lineno} {node.name}: {n} parameters")
    return out


def test_no_module_function_or_signature_is_over_its_limit() -> None:
    found = [line for p in _modules() for line in _too_big(p)]
    assert not found, "\n".join(found)


def test_the_size_check_sees_each_limit(tmp_path) -> None:
    long_body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    params = ", ".join(f"a{i}" for i in range(MAX_PARAMETERS)) + ", *, k"
    (tmp_path / "m.py").write_text(f"def long():\n{long_body}\n\nclass C:\n    def wide(self, {params}):\n        pass\n"
                                   + "\n" * MAX_MODULE_LINES)
    found = _too_big(tmp_path / "m.py", tmp_path)
    assert [f.split(": ", 1)[1] for f in found] == [f"{MAX_MODULE_LINES + MAX_FUNCTION_LINES + 6} lines",
                                                   f"{MAX_FUNCTION_LINES + 1} lines",
                                                   f"{MAX_PARAMETERS + 1} parameters"]
