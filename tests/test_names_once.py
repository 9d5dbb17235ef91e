"""Each family of names the user chooses from (design methods, planners, Niryo clients, magnet shapes) is defined
once, and the command line offers exactly the library's: a new member lands everywhere by landing there. (A
shape's name is its module's: ``twin.bench.shapes``, where ``tests/test_shapes.py`` adds one.)"""
import argparse
import ast
from pathlib import Path

import pytest

from bridge.links.clients import CLIENTS
from magtwin.cli import build_parser
from twin.bench.holes import HOLES
from twin.bench.shapes import SHAPES
from twin.design.methods import METHODS, ORDER
from twin.planning.planners import PLANNERS

ROOT = Path(__file__).resolve().parents[1]
FAMILIES = {"design methods": (set(ORDER), "twin/design/methods.py"),
            "planners": (set(PLANNERS), "twin/planning/planners.py"),
            "clients": (set(CLIENTS), "bridge/links/clients.py"),
            "magnet shapes": (set(SHAPES), "twin/bench/shapes/"),
            "magnet holes": (set(HOLES), "twin/bench/holes.py")}


def _options(parser: argparse.ArgumentParser, path=()):
    """(command path, option string, choices) of every option with choices, through all subcommands."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _options(sub, (*path, name))
        elif action.choices is not None and action.option_strings:
            yield " ".join(path), action.option_strings[-1], tuple(action.choices)


@pytest.fixture(scope="module")
def options():
    return list(_options(build_parser()))


def test_the_command_line_offers_exactly_the_librarys_names(options):
    by_option = {}
    for command, option, choices in options:
        by_option.setdefault(option, []).append((command, choices))
    assert {c for _, c in by_option["--planner"]} == {PLANNERS} and len(by_option["--planner"]) >= 2
    assert {c for _, c in by_option["--client"]} == {CLIENTS} and len(by_option["--client"]) >= 4
    design = dict(by_option["--method"])["design"]
    assert design == METHODS
    assert {c for _, c in by_option["--hole"]} == {HOLES}


def _literal_sequences(path: Path):
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            values = {e.value for e in node.elts if isinstance(e, ast.Constant) and isinstance(e.value, str)}
            if len(values) >= 2:
                yield node.lineno, values


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_no_second_list_of_a_familys_names_in_our_code(family):
    names, home = FAMILIES[family]
    found = []
    for package in ("twin", "calibration", "bridge", "magtwin", "tools"):
        for path in (ROOT / package).rglob("*.py"):
            if path.relative_to(ROOT).as_posix().startswith(home):
                continue
            found += [f"{path.relative_to(ROOT)}:{line}" for line, values in _literal_sequences(path)
                      if len(values & names) >= 2]
    assert not found, f"the {family} are listed again (define them in {home} only): {found}"


def test_the_checker_sees_a_second_list(tmp_path):
    (tmp_path / "m.py").write_text('X = ("roadmap", "RRTConnect")\ny = ["a"]\n')
    assert [v for _, v in _literal_sequences(tmp_path / "m.py")] == [{"roadmap", "RRTConnect"}]
