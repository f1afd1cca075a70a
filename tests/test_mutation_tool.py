"""bench/mutation.py makes the mutants it names (the mutation run itself is a benchmark)."""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location("mutation", ROOT / "bench" / "mutation.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_named_mutants_are_among_those_made():
    m = _tool()
    src = (ROOT / "src/teleseg/protocols/remote.py").read_text()
    tree = ast.parse(src)
    funcs = ["SegmentRemote._release", "WaypointRemote.sample_rest"]
    sites = m._sites(tree, funcs)
    descs = [d for _, _, d in sites]
    assert any(d.startswith("SegmentRemote._release") and "min -> max" in d for d in descs)
    assert sum(d.startswith("WaypointRemote.sample_rest") and "Lt -> LtE" in d
               for d in descs) >= 2  # both sides of last_waypoint < i < n - 1
    codes = [m._mutate(tree, k, funcs)[0] for k, d in enumerate(descs) if "min -> max" in d]
    assert any("max((self.shared[top, c] for c in others))" in c for c in codes)
    for code in codes:
        assert code != ast.unparse(tree)
        compile(code, "remote.py", "exec")
    # nothing outside the named functions is touched
    assert all(d.split(":")[0] in funcs for d in descs)


def test_every_mutant_compiles_and_differs():
    m = _tool()
    tree = ast.parse((ROOT / "src/teleseg/recognition/commit.py").read_text())
    base = ast.unparse(tree)
    n = len(m._sites(tree, None))
    assert n > 10
    codes = {m._mutate(tree, i, None)[0] for i in range(n)}
    assert base not in codes
    for c in codes:
        compile(c, "commit.py", "exec")


def test_a_site_is_unreached_only_when_no_line_of_its_statement_ran():
    m = _tool()
    src = ("def f(x, y=1):\n"
           "    if x > 0:\n"
           "        return x + 1\n"
           "    return min(x,\n"
           "               y * 2)\n")
    tree = ast.parse(src)
    descs = [d for _, _, d in m._sites(tree, None)]
    assert len(descs) == 8  # the default, Gt, 0, Add, 1, min, Mult and 2 (one per site)
    by = dict(zip(descs, m._reached(tree, None, {1, 2, 3}), strict=True))
    assert by["f:1 1 -> 2"]  # the signature's default: reached, since f was called
    assert not m._reached(tree, None, {1})[0]  # f defined (import) but never called
    assert by["f:2 Gt -> GtE"] and by["f:3 Add -> Sub"]
    assert not by["f:4 min -> max"] and not by["f:5 Mult -> Div"]  # return min(...) never ran
    by = dict(zip(descs, m._reached(tree, None, {1, 2, 4}), strict=True))
    assert not by["f:3 Add -> Sub"] and by["f:5 Mult -> Div"]  # a line of the statement ran


def test_a_mutant_runs_only_the_tests_of_its_statement_the_fastest_first():
    m = _tool()
    src = ("def f(x):\n"
           "    y = x + 1\n"
           "    return y * 2\n")
    tree = ast.parse(src)
    by_line = {2: ["t::slow", "t::fast"], 3: ["t::slow"]}
    sites = m._tests_of(tree, None, by_line, ["t"], {"t::slow": 9.0, "t::fast": 0.5})
    # the sites: x + 1 (line 2), y * 2 (line 3), then their numbers 1 and 2
    assert sites == [["t::fast", "t::slow"], ["t::slow"], ["t::fast", "t::slow"], ["t::slow"]]
    # without durations: in the order the tests ran
    assert m._tests_of(tree, None, by_line, ["t"])[0] == ["t::slow", "t::fast"]
    assert m._tests_of(tree, None, {}, ["t"]) == [[], [], [], []]  # nothing ran: unreached


def test_a_default_runs_the_tests_that_call_its_function():
    m = _tool()
    src = ('def f(x, y=1):\n'
           '    """Doc."""\n'
           '    return x\n')
    tree = ast.parse(src)
    assert m._tests_of(tree, None, {1: [None], 3: ["t::calls"]}, ["t"]) == [["t::calls"]]


def test_a_nested_functions_sites_are_counted_once_and_kept_with_its_enclosing_one():
    # a nested function is a scope of its own: its sites were also counted in the enclosing
    # function's walk, so every one of them was made (and run) twice
    m = _tool()
    src = ("def f(x):\n"
           "    def g(y):\n"
           "        return y + 1\n"
           "    return g(x) * 2\n")
    tree = ast.parse(src)
    descs = [d for _, _, d in m._sites(tree, None)]
    assert sorted(descs) == ["f.g:3 1 -> 2", "f.g:3 Add -> Sub", "f:4 2 -> 3", "f:4 Mult -> Div"]
    # naming the enclosing function takes in what it defines; naming the nested one, only it
    assert sorted(d for _, _, d in m._sites(tree, ["f"])) == sorted(descs)
    assert sorted(d for _, _, d in m._sites(tree, ["f.g"])) == ["f.g:3 1 -> 2",
                                                              "f.g:3 Add -> Sub"]
