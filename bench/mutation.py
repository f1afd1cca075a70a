#!/usr/bin/env python
"""Mutation testing of the rules the protocols live on: do the tests notice when one changes?

Usage::

    python bench/mutation.py [--only WORD,..] [--json PATH]
    python bench/mutation.py --target FILE[:FUNC,FUNC..] [--target ...] --tests "ARGS" [--json PATH]

For every mutation site in the target (a whole module, or only the named functions, methods
as ``Class.method``) one mutant is made, the kind mutmut makes: a comparison flipped at its
boundary (``<`` / ``<=``, ``>`` / ``>=``, ``==`` / ``!=``, ``in`` / ``not in``), ``and`` /
``or``, ``+`` / ``-``, ``*`` / ``/``, ``**`` -> ``*``, ``min`` / ``max``, a number ``n`` ->
``n + 1``, ``not x`` -> ``x``. Each mutant is written into a copy of ``src/`` (the repository
itself is never touched) and the given tests run against it (``PYTHONPATH`` first); a mutant
is *killed* when they fail. The unmutated copy must pass first. Prints a table and the
survivors; ``--json`` writes every mutant's outcome. The score is killed / all.

Two things keep a run short enough for a shared machine. The unmutated run, with a probe
before every statement of the target (:func:`instrumented`), records which tests execute
which of its lines; each mutant is then run against the tests that
executed its statement only (all of them for a function's signature), and a mutant whose
statement no test runs cannot be noticed, so it is reported as ``unreached`` (a survivor)
without running anything. And each test run is
a fork of this process, which has imported the heavy third-party modules once (numpy, scipy,
pytest, ...); the child drops every ``teleseg`` module, puts the mutated copy first on
``sys.path`` and runs ``pytest.main`` (``--subprocess``: a fresh interpreter per run instead).
By default the parent also keeps teleseg imported (from the copy), and a child does
not re-import it: it executes the mutant's text as a module of its own and copies every
function's code and defaults onto the loaded module (:func:`_patch_module`), so every
reference to them runs the mutant, for about half a second less per run (``--reimport``:
drop and re-import teleseg in every child, as before; also the fallback when a function's
closure differs). Each mutant's tests run the fastest first, so that ``-x`` stops at the
cheapest one that fails, with a time limit of 15 s + 4x what they took unmutated;
``--json`` is written as the run goes, and ``--rerun JSON`` runs only the mutants that
survived in an earlier run (the others keep their outcome).
The tests' small trained bank (``small_bank`` in tests/conftest.py) is trained by the first
run of a target and loaded by the later ones (``TELESEG_TEST_BANK_CACHE``; not for targets
that training runs, ``cloud/``, ``models/``, ``data/``; the unmutated tests must pass with it).

Default targets (issue 12): ``recognition/commit.py``, Protocol III's release and Protocol
I's way-point rule (``protocols/remote.py``), the Edge's command handling
(``protocols/edge.py``), the re-timed synthesis (``synthesis/reference.py``), each with the
tests that cover it. Needs no extra package; slow (one pytest run per mutant), run niced.
"""

from __future__ import annotations

import argparse
import ast
import copy
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

DEFAULT = [
    ("src/teleseg/recognition/commit.py", None,
     ["tests/test_recognition.py", "tests/test_protocol_rules.py", "-k", "commit"]),
    ("src/teleseg/protocols/remote.py", ["SegmentRemote._release", "WaypointRemote.sample_rest"],
     ["tests/test_protocol_rules.py", "-k", "protocol_iii or protocol_i_"]),
    ("src/teleseg/protocols/edge.py", ["Edge.on_message"],
     ["tests/test_protocol_rules.py", "tests/test_protocols.py", "-k",
      "edge or expired or unknown or revised"]),
    ("src/teleseg/synthesis/reference.py", ["synthesize_predicted", "compress_states"],
     ["tests/test_protocol_rules.py", "-k", "faster"]),
]

UNMUTATED_TIMEOUT_S = 3600.0
"""The unmutated runs' time limit (they must pass; on a loaded machine they are slow)."""

FLIP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq,
        ast.NotEq: ast.Eq, ast.In: ast.NotIn, ast.NotIn: ast.In, ast.Is: ast.IsNot,
        ast.IsNot: ast.Is}
BINOP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult,
         ast.Pow: ast.Mult, ast.FloorDiv: ast.Div}


def _sites(tree: ast.Module, funcs: list[str] | None):
    """(node path, description) of every mutation site inside ``funcs`` (None: everywhere)."""
    scopes = []

    def walk(node, qual, inside):
        # a function inside a selected one is selected with it (a scope of its own)
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.ClassDef)):
                q = f"{qual}.{child.name}" if qual else child.name
                sel = isinstance(child, ast.FunctionDef) and (funcs is None or q in funcs
                                                              or inside)
                if sel:
                    scopes.append((q, child))
                walk(child, q, sel or (inside and isinstance(child, ast.ClassDef)))

    def own(fn):
        """The nodes of ``fn`` but those of the functions defined in it (their own scopes:
        counted there, once)."""
        todo = list(ast.iter_child_nodes(fn))
        while todo:
            node = todo.pop(0)
            yield node
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                todo.extend(ast.iter_child_nodes(node))

    walk(tree, "", False)
    out = []
    for q, fn in scopes:
        for node in own(fn):
            if isinstance(node, ast.Compare):
                for i, op in enumerate(node.ops):
                    if type(op) in FLIP:
                        out.append((node, ("cmp", i), f"{q}:{node.lineno} "
                                    f"{type(op).__name__} -> {FLIP[type(op)].__name__}"))
            elif isinstance(node, ast.BinOp) and type(node.op) in BINOP:
                out.append((node, ("bin",), f"{q}:{node.lineno} {type(node.op).__name__} -> "
                            f"{BINOP[type(node.op)].__name__}"))
            elif isinstance(node, ast.BoolOp):
                out.append((node, ("bool",), f"{q}:{node.lineno} "
                            f"{type(node.op).__name__} -> swapped"))
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                  and node.func.id in ("min", "max")):
                out.append((node, ("minmax",), f"{q}:{node.lineno} {node.func.id} -> "
                            f"{'max' if node.func.id == 'min' else 'min'}"))
            elif (isinstance(node, ast.Constant) and type(node.value) in (int, float)
                  and not isinstance(node.value, bool)):
                out.append((node, ("num",), f"{q}:{node.lineno} {node.value!r} -> "
                            f"{node.value + 1!r}"))
            elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
                out.append((node, ("not",), f"{q}:{node.lineno} not x -> x"))
    return out


def _mutate(tree: ast.Module, index: int, funcs) -> tuple[str, str]:
    """The source of ``tree`` with mutation site ``index`` applied, and its description."""
    t = copy.deepcopy(tree)
    node, how, desc = _sites(t, funcs)[index]
    kind = how[0]
    if kind == "cmp":
        node.ops[how[1]] = FLIP[type(node.ops[how[1]])]()
    elif kind == "bin":
        node.op = BINOP[type(node.op)]()
    elif kind == "bool":
        node.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
    elif kind == "minmax":
        node.func.id = "max" if node.func.id == "min" else "min"
    elif kind == "num":
        node.value = node.value + 1
    elif kind == "not":
        parent = next(p for p in ast.walk(t) for c in ast.iter_child_nodes(p) if c is node)
        for field, value in ast.iter_fields(parent):
            if value is node:
                setattr(parent, field, node.operand)
            elif isinstance(value, list):
                for i, v in enumerate(value):
                    if v is node:
                        value[i] = node.operand
    return ast.unparse(ast.fix_missing_locations(t)), desc


def _run_tests(src_root: Path, tests: list[str], timeout: float) -> tuple[bool, float]:
    """The tests against ``src_root`` in a fresh interpreter: (passed, seconds)."""
    env = dict(os.environ, PYTHONPATH=str(src_root), OPENBLAS_NUM_THREADS="1",
               MPLBACKEND="Agg")  # (and TELESEG_TEST_BANK_CACHE, when main set it)
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                            *tests], cwd=ROOT, env=env, capture_output=True, timeout=timeout)
        ok = p.returncode == 0
    except subprocess.TimeoutExpired:
        ok = False  # a mutant that hangs the tests is caught too
    return ok, time.perf_counter() - t0


def _drop_teleseg() -> None:
    for name in [k for k in sys.modules if k == "teleseg" or k.startswith("teleseg.")
                 or k == "conftest" or k == "tests" or k.startswith("tests.")]:
        del sys.modules[name]


def _preimport(src_root: Path) -> None:
    """Import teleseg (and so its third-party modules) once in this process, then forget
    teleseg itself: every forked test run imports its own, possibly mutated, copy."""
    import pytest  # noqa: F401

    sys.path.insert(0, str(src_root))
    try:
        import importlib

        for mod in ("teleseg", "teleseg.protocols", "teleseg.synthesis", "teleseg.cloud.train",
                    "teleseg.recognition", "teleseg.sim.teleop"):
            try:
                importlib.import_module(mod)
            except ImportError:
                pass
        for mod in ("hypothesis", "scipy.linalg", "scipy.special", "scipy.stats"):
            try:
                importlib.import_module(mod)
            except ImportError:
                pass
    finally:
        sys.path.remove(str(src_root))
        _drop_teleseg()


class _PatchError(Exception):
    """The mutant cannot be put into the loaded module in place (the child re-imports)."""


def _functions_of(obj, module: str, seen: set, out: dict, prefix: str = "") -> None:
    """Every Python function defined in ``module`` reachable from ``obj`` (a module or a
    class), by qualified name: plain functions, methods, static and class methods, property
    accessors, and the functions under decorators (``__wrapped__``, e.g. ``lru_cache``)."""
    if id(obj) in seen:
        return
    seen.add(id(obj))
    for name, v in list(vars(obj).items()):
        cands = [v]
        if isinstance(v, (staticmethod, classmethod)):
            cands = [v.__func__]
        elif isinstance(v, property):
            cands = [f for f in (v.fget, v.fset, v.fdel) if f is not None]
        for c in cands:
            while not isinstance(c, type) and hasattr(c, "__wrapped__") \
                    and not hasattr(c, "__code__"):
                c = c.__wrapped__
            if isinstance(c, type) and getattr(c, "__module__", None) == module:
                _functions_of(c, module, seen, out, f"{prefix}{name}.")
            elif hasattr(c, "__code__") and getattr(c, "__module__", None) == module:
                out.setdefault(f"{prefix}{name}" if cands[0] is c or len(cands) == 1
                               else f"{prefix}{name}.{c.__name__}", c)


def _patch_module(name: str, source: str, path: str) -> None:
    """Put ``source`` (a mutant, or the instrumented module) into the already imported module
    ``name`` in place: the new text is executed as a module of its own and every function's
    code and defaults are copied onto the loaded one, so every reference to them (other
    modules' ``from .x import f``, subclasses, instances) runs the new code. Raises
    :class:`_PatchError` when a function's shape differs (its closure)."""
    import types

    old = sys.modules.get(name)
    if old is None:
        raise _PatchError(f"{name} is not imported")
    new = types.ModuleType(name)
    new.__dict__.update(__file__=path, __package__=old.__package__, __spec__=old.__spec__,
                        __builtins__=__builtins__)
    exec(compile(source, path, "exec"), new.__dict__)
    olds: dict = {}
    news: dict = {}
    _functions_of(old, name, set(), olds)
    _functions_of(new, name, set(), news)
    if set(olds) != set(news):
        raise _PatchError(f"{name}: other functions in the new text")
    for q, f in olds.items():
        g = news[q]
        try:
            f.__code__ = g.__code__
        except ValueError as exc:  # a different number of closure cells
            raise _PatchError(f"{q}: {exc}") from None
        f.__defaults__ = g.__defaults__
        f.__kwdefaults__ = g.__kwdefaults__


class _CurrentTest:
    """pytest plugin: the node id of the test being run (setup, call and teardown), and each
    test's duration (its three phases, s)."""

    nodeid: str | None = None
    durations: dict[str, float] = {}

    def pytest_runtest_logstart(self, nodeid, location):
        _CurrentTest.nodeid = nodeid

    def pytest_runtest_logreport(self, report):
        d = _CurrentTest.durations
        d[report.nodeid] = d.get(report.nodeid, 0.0) + float(report.duration)


class _Probes(ast.NodeTransformer):
    """Instruments a module: ``_mutation_probe(line)`` before every statement inside its
    functions and classes (``line``: the statement's own line; a function's docstring stays
    its first statement). Nothing else runs slower, unlike a trace function."""

    def visit_Module(self, node):
        for st in node.body:
            self.visit(st)
        return node

    def generic_visit(self, node):
        super().generic_visit(node)
        for name in ("body", "orelse", "finalbody"):
            stmts = getattr(node, name, None)
            if not (isinstance(stmts, list) and stmts
                    and all(isinstance(x, ast.stmt) for x in stmts)):
                continue
            out = []
            for k, st in enumerate(stmts):
                doc = (k == 0 and isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant)
                       and isinstance(st.value.value, str))
                if not doc:
                    out.append(ast.Expr(ast.Call(ast.Name("_mutation_probe", ast.Load()),
                                                 [ast.Constant(st.lineno)], [])))
                out.append(st)
            setattr(node, name, out)
        return node


def instrumented(unparsed: str) -> str:
    """``unparsed`` (an ``ast.unparse`` output) with a probe before each statement, the probes
    naming the statements' lines in ``unparsed``."""
    tree = _Probes().visit(ast.parse(unparsed))
    return ast.unparse(ast.fix_missing_locations(tree))


_PATCH: dict = {}
"""In patch mode (the default with forks): ``module`` (the target's dotted name), ``path``
(its file in the copy): the children patch the module the parent imported, from the file."""


def _fork_tests(src_root: Path, tests: list[str], timeout: float,
                trace: bool = False, lines_out: Path | None = None) -> tuple[bool, float]:
    """The tests against ``src_root`` in a forked child of this process: (passed, seconds).
    With ``trace``, the target is :func:`instrumented` and the child records which tests ran
    which of its lines into ``lines_out`` (JSON: ``lines``: line -> node ids, lines run at
    import, in no test, under ``null``; ``durations``: node id -> seconds)."""
    t0 = time.perf_counter()
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        code = 98
        try:
            os.chdir(ROOT)
            os.environ.update(OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
            log = os.environ.get("MUTATION_LOG")  # a file for the children's output
            null = os.open(log or os.devnull, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
            os.dup2(null, 1)
            os.dup2(null, 2)
            seen: dict[int, set] = {}
            if trace:
                import builtins

                def probe(line):
                    seen.setdefault(line, set()).add(_CurrentTest.nodeid)

                builtins._mutation_probe = probe  # what the instrumented target calls
            patched = False
            if _PATCH:
                try:
                    _patch_module(_PATCH["module"], Path(_PATCH["path"]).read_text(),
                                  _PATCH["path"])
                    patched = True
                except _PatchError:
                    pass
            if not patched:  # a fresh import of every teleseg module, the target's text
                _drop_teleseg()
                if str(src_root) in sys.path:
                    sys.path.remove(str(src_root))
                sys.path.insert(0, str(src_root))
            import pytest

            code = int(pytest.main(["-x", "-q", "-p", "no:cacheprovider", *tests],
                                   plugins=[_CurrentTest()]))
            if lines_out is not None:
                lines_out.write_text(json.dumps({
                    "lines": {str(k): sorted(v, key=str) for k, v in seen.items()},
                    "durations": _CurrentTest.durations}))
        except BaseException:  # noqa: BLE001 - any crash of a mutant is a failed run
            import traceback

            traceback.print_exc()
            code = 99
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    deadline = t0 + timeout
    try:
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                pid = 0
                ok = os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
                return ok, time.perf_counter() - t0
            if time.perf_counter() > deadline:  # a mutant that hangs the tests is caught too
                return False, time.perf_counter() - t0
            time.sleep(0.02)
    finally:
        if pid:  # timed out, or this process is being stopped: the child goes with it
            os.kill(pid, 9)
            os.waitpid(pid, 0)


def _site_lines(tree: ast.Module, funcs) -> list[range | None]:
    """Per mutation site of ``tree``: the lines of its innermost statement (for a compound
    statement, of its header); for a default in a function's signature, those of the
    function's first statement (a default is evaluated at import but only used by calls)."""
    parents = {}
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            parents[child] = node
    out = []
    for node, _, _ in _sites(tree, funcs):
        st = node
        while not isinstance(st, ast.stmt):
            st = parents[st]
        if isinstance(st, (ast.FunctionDef, ast.AsyncFunctionDef)):
            # a default of the signature: it matters when the function runs, so the tests
            # of its first statement (the one after the docstring) are those that call it
            first = [b for b in st.body if not (isinstance(b, ast.Expr)
                                                and isinstance(b.value, ast.Constant)
                                                and isinstance(b.value.value, str))]
            st = first[0] if first else None
        if st is None or isinstance(st, ast.ClassDef):
            out.append(None)
            continue
        body = getattr(st, "body", None)
        last = (body[0].lineno - 1 if isinstance(body, list) and body
                and isinstance(body[0], ast.stmt) else st.end_lineno)
        out.append(range(st.lineno, max(last, st.lineno) + 1))
    return out


def _reached(tree: ast.Module, funcs, lines: set[int]) -> list[bool]:
    """Per mutation site of ``tree`` (the unparsed source's own tree, whose line numbers are
    those of the file that ran): could the tests have executed it? A site counts as reached
    when a line of its innermost statement ran (for a compound statement, of its header; for
    a default in a function's signature, of the function's first statement: it was called)."""
    return [r is None or any(ln in lines for ln in r) for r in _site_lines(tree, funcs)]


def _tests_of(tree: ast.Module, funcs, by_line: dict[int, list], tests: list[str],
              durations: dict[str, float] | None = None):
    """Per mutation site: the node ids of the tests that ran its statement, the fastest first
    (``durations``: node id -> seconds of the unmutated run; without it, in the order they
    ran), so that a killed mutant stops (``-x``) at the cheapest test that notices it
    (None: the whole selection, ``tests``; a signature's site, or lines run outside any
    test; []: no test ran it)."""
    order = {}
    for ids in by_line.values():
        for i in ids:
            if i is not None:
                order.setdefault(i, len(order))
    if durations:
        order = {i: (durations.get(i, float("inf")), k) for i, k in order.items()}
    out = []
    for r in _site_lines(tree, funcs):
        if r is None:
            out.append(None)
            continue
        ids = {i for ln in r for i in by_line.get(ln, ())}
        if None in ids:
            out.append(None)
        else:
            out.append(sorted(ids, key=order.get))
    return out


def _module_name(path: str) -> str:
    """``src/teleseg/protocols/edge.py`` -> ``teleseg.protocols.edge``."""
    parts = list(Path(path).relative_to("src").with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _targets(args) -> list[tuple[str, list[str] | None, list[str]]]:
    if not args.target:
        return [t for t in DEFAULT
                if not args.only or any(w in t[0] for w in args.only.split(","))]
    if not args.tests:
        raise SystemExit("mutation.py: --target needs --tests (the test selection to run)")
    tests = shlex.split(args.tests)
    out = []
    for spec in args.target:
        path, _, funcs = spec.partition(":")
        if not (ROOT / path).is_file():
            raise SystemExit(f"mutation.py: --target {path}: no such file under {ROOT}")
        out.append((path, funcs.split(",") if funcs else None, tests))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", default=None)
    ap.add_argument("--timeout", type=float, default=120.0,
                    help="per mutant's test run (s; at least 3x the unmutated run)")
    ap.add_argument("--min-timeout", type=float, default=30.0,
                    help="a mutant's limit is 15 s + 4x what its tests took unmutated, at "
                         "least this (s) and at most --timeout")
    ap.add_argument("--only", default=None,
                    help="comma-separated: run only default targets whose path contains one of "
                         "these")
    ap.add_argument("--target", action="append", default=[],
                    help="FILE[:FUNC,Class.method,..] instead of the defaults (repeatable)")
    ap.add_argument("--tests", default=None,
                    help="pytest arguments for --target, one string (e.g. \"tests/a.py -k x\")")
    ap.add_argument("--subprocess", action="store_true",
                    help="a fresh interpreter per test run instead of a fork")
    ap.add_argument("--reimport", action="store_true",
                    help="each forked run imports teleseg afresh (default: the parent keeps it "
                         "imported and the child puts the mutant into the loaded module)")
    ap.add_argument("--no-cache", action="store_true",
                    help="train the tests' small bank in every run (TELESEG_TEST_BANK_CACHE)")
    ap.add_argument("--all-sites", action="store_true",
                    help="run mutants on lines the tests never execute too")
    ap.add_argument("--rerun", default=None, metavar="JSON",
                    help="an earlier run's --json: run only the mutants that survived there "
                         "(the others keep their outcome, marked 'earlier'); the same "
                         "targets and source")
    args = ap.parse_args(argv)
    earlier: dict[tuple[str, str, int], dict] = {}
    if args.rerun:
        # keyed by the mutant's text and which of the mutants with that text it is, so
        # that a site added or removed elsewhere in the file does not shift the others
        seen_desc: dict = {}
        for r in json.loads(Path(args.rerun).read_text()):
            k = seen_desc[r["file"], r["mutant"]] = seen_desc.get((r["file"], r["mutant"]), -1) + 1
            earlier[r["file"], r["mutant"], k] = r
    targets = _targets(args)
    use_fork = not args.subprocess and hasattr(os, "fork")
    patch = use_fork and not args.reimport
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "src"
        shutil.copytree(ROOT / "src", src, ignore=shutil.ignore_patterns("__pycache__"))
        if use_fork:
            _preimport(src)
        if patch:  # teleseg stays imported (from the copy): each child patches its target
            import importlib

            sys.path.insert(0, str(src))
            for mod in ("teleseg", "teleseg.protocols", "teleseg.synthesis",
                        "teleseg.recognition", "teleseg.sim.teleop",
                        *(_module_name(t[0]) for t in targets)):
                try:
                    importlib.import_module(mod)
                except ImportError:
                    pass
        for path, funcs, tests in targets:
            target = src / Path(path).relative_to("src")
            original = target.read_text()
            _PATCH.clear()
            if patch and _module_name(path) in sys.modules:
                _PATCH.update(module=_module_name(path), path=str(target))
            tree = ast.parse(original)
            unparsed = ast.unparse(tree)
            lines_file = Path(tmp) / "lines.json"
            # the tests' small trained bank, trained once and loaded by every later run
            # (tests/conftest.py), unless the target is code that training runs
            # (one cache for the targets of a run that training does not run: the banks are
            # trained from the unmutated code, the same for each; saved once, checked once)
            cache = Path(tmp) / "bank-cache"
            trains = any(f"src/teleseg/{d}/" in path for d in ("cloud", "models", "data"))
            os.environ.pop("TELESEG_TEST_BANK_CACHE", None)
            if not trains and not args.no_cache:
                cache.mkdir(exist_ok=True)
                os.environ["TELESEG_TEST_BANK_CACHE"] = str(cache)
            cached_before = set(cache.iterdir()) if cache.is_dir() else set()
            if use_fork:
                target.write_text(instrumented(unparsed))
                ok, secs = _fork_tests(src, tests, UNMUTATED_TIMEOUT_S, trace=True,
                                       lines_out=lines_file)
                target.write_text(unparsed)
                if ok and "TELESEG_TEST_BANK_CACHE" in os.environ \
                        and set(cache.iterdir()) != cached_before:  # banks saved just now
                    ok, secs = _fork_tests(src, tests, UNMUTATED_TIMEOUT_S)  # cached bank
            else:
                target.write_text(unparsed)
                ok, secs = _run_tests(src, tests, UNMUTATED_TIMEOUT_S)
            # a mutant's run may take a few times the unmutated one (the machine is shared)
            timeout = max(args.timeout, 3.0 * secs)
            if not ok:
                print(f"{path}: the tests fail without any mutation; skipped", file=sys.stderr)
                target.write_text(original)
                continue
            n = len(_sites(tree, funcs))
            per_site: list = [None] * n  # the tests to run per mutant (None: all of them)
            durations: dict[str, float] = {}
            if use_fork and not args.all_sites and lines_file.exists():
                probed = json.loads(lines_file.read_text())
                by_line = {int(k): v for k, v in probed["lines"].items()}
                durations = probed["durations"]
                per_site = _tests_of(ast.parse(unparsed), funcs, by_line, tests, durations)
                assert len(per_site) == n
            unreached = sum(t == [] for t in per_site)
            print(f"{path} ({', '.join(funcs) if funcs else 'all'}): {n} mutants, "
                  f"{unreached} on lines the tests never run; tests {' '.join(tests)} "
                  f"({secs:.0f} s unmutated)", flush=True)
            occurrence: dict[str, int] = {}
            for i in range(n):
                code, desc = _mutate(tree, i, funcs)
                occurrence[desc] = occurrence.get(desc, -1) + 1
                before = earlier.get((path, desc, occurrence[desc]))
                if before is not None and before["killed"]:
                    results.append(dict(before, status="earlier"))
                    continue
                if per_site[i] == []:
                    results.append({"file": path, "index": i, "mutant": desc, "killed": False,
                                    "status": "unreached", "seconds": 0.0})
                    print(f"  unreached {desc}", flush=True)
                    continue
                target.write_text(code)
                # only the tests that ran the mutated statement (-k/-m of the selection
                # already applied: node ids name the tests themselves)
                run = tests if per_site[i] is None else per_site[i]
                limit = timeout
                if per_site[i] is not None and durations:
                    # 4x what these tests took unmutated, plus start-up: a mutant that loops
                    # costs seconds, not the whole selection's limit
                    limit = min(timeout, max(args.min_timeout,
                                             15.0 + 4.0 * sum(durations.get(t, timeout)
                                                              for t in run)))
                if use_fork:
                    survived, secs = _fork_tests(src, run, limit)
                else:
                    survived, secs = _run_tests(src, run, limit)
                results.append({"file": path, "index": i, "mutant": desc, "killed": not survived,
                                "status": "survived" if survived else "killed",
                                "seconds": secs})
                print(f"  {'survived ' if survived else 'killed   '} {desc} ({secs:.1f} s, "
                      f"{'all' if per_site[i] is None else len(per_site[i])} tests)", flush=True)
                if args.json:  # as it goes: a stopped run can be resumed with --rerun
                    Path(args.json).write_text(json.dumps(results, indent=1))
            target.write_text(original)
    print()
    print("| file | mutants | killed | not reached | score |")
    print("|---|---:|---:|---:|---:|")
    for path in dict.fromkeys(r["file"] for r in results):
        rs = [r for r in results if r["file"] == path]
        k = sum(r["killed"] for r in rs)
        u = sum(r["status"] == "unreached" for r in rs)
        print(f"| {path} | {len(rs)} | {k} | {u} | {k / len(rs):.0%} |")
    k = sum(r["killed"] for r in results)
    if results:
        u = sum(r["status"] == "unreached" for r in results)
        print(f"| all | {len(results)} | {k} | {u} | {k / len(results):.0%} |")
    for r in results:
        if not r["killed"]:
            print(f"{r['status']}: {r['file']} {r['mutant']}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
