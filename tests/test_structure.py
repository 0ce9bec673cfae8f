"""The package's layout: no import cycle between modules (function-level imports count), and the
stages that read runs (report) are not imported by the stage that writes them (predict)."""

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "gaitpredict"


def _type_checking_only(tree: ast.AST) -> set[int]:
    """Ids of the import nodes inside ``if TYPE_CHECKING:`` blocks (annotations only, never run)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            out |= {id(n) for n in ast.walk(node)}
    return out


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    skip = _type_checking_only(tree)
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("gaitpredict"):
            out |= {node.module} if node.module != "gaitpredict" else {f"gaitpredict.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("gaitpredict")}
    return out


def _graph() -> dict[str, set[str]]:
    return {".".join(("gaitpredict", *p.relative_to(SRC).with_suffix("").parts)).removesuffix(".__init__"): _imports(p)
            for p in SRC.rglob("*.py")}


def _reach(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), list(graph.get(start, ()))
    while todo:
        d = todo.pop()
        if d not in seen:
            seen.add(d)
            todo += graph.get(d, ())
    return seen


def test_no_import_cycle_between_modules():
    graph = _graph()
    assert len(graph) > 40 and "gaitpredict.sim.simulator" in graph["gaitpredict.predict.evaluate"]
    cycles = sorted({tuple(sorted((a, b))) for a in graph for b in _reach(graph, a) if b != a and a in _reach(graph, b)})
    assert not cycles, f"import cycles: {cycles}"


def test_predict_does_not_import_report():
    graph = _graph()
    for module, deps in graph.items():
        if module.startswith("gaitpredict.predict"):
            assert not [d for d in deps if d.startswith("gaitpredict.report")], module


def test_importing_the_package_changes_no_global_state():
    """No environment variable set and no Gymnasium environment registered by an import: the CLI
    and ``policy.env.register`` do those when asked."""
    import os
    import subprocess
    import sys

    code = ("import os, gymnasium as gym\n"
            "import gaitpredict.cli, gaitpredict.policy.env, gaitpredict.policy.ppo, gaitpredict.predict.run, "
            "gaitpredict.report.html, gaitpredict.report.video\n"
            "print(os.environ.get('MUJOCO_GL'), 'gaitpredict/Imitation-v0' in gym.registry)")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
    assert out.split() == ["None", "False"]
