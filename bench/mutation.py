#!/usr/bin/env python
"""Mutation testing of the rules the protocols live on: do the tests notice when one changes?

Usage::

    python bench/mutation.py [--target FILE[:FUNC,FUNC..]]... [--tests ARGS] [--json PATH]

For every mutation site in the target (a whole module, or only the named functions, methods
as ``Class.method``) one mutant is made, the kind mutmut makes: a comparison flipped at its
boundary (``<`` / ``<=``, ``>`` / ``>=``, ``==`` / ``!=``, ``in`` / ``not in``), ``and`` /
``or``, ``+`` / ``-``, ``*`` / ``/``, ``**`` -> ``*``, ``min`` / ``max``, a number ``n`` ->
``n + 1``, ``not x`` -> ``x``. Each mutant is written into a copy of ``src/`` (the repository
itself is never touched) and the given tests run against it (``PYTHONPATH`` first); a mutant
is *killed* when they fail. The unmutated copy must pass first. Prints a table and the
survivors; ``--json`` writes every mutant's outcome. The score is killed / all.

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
    ("src/teleseg/protocols/remote.py", ["SegmentRemote._release", "WaypointRemote.on_sample"],
     ["tests/test_protocol_rules.py", "-k", "protocol_iii or protocol_i_"]),
    ("src/teleseg/protocols/edge.py", ["Edge.on_message"],
     ["tests/test_protocol_rules.py", "tests/test_protocols.py", "-k",
      "edge or expired or unknown or revised"]),
    ("src/teleseg/synthesis/reference.py", ["synthesize_predicted", "compress_states"],
     ["tests/test_protocol_rules.py", "-k", "faster"]),
]

FLIP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq,
        ast.NotEq: ast.Eq, ast.In: ast.NotIn, ast.NotIn: ast.In, ast.Is: ast.IsNot,
        ast.IsNot: ast.Is}
BINOP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult,
         ast.Pow: ast.Mult, ast.FloorDiv: ast.Div}


def _sites(tree: ast.Module, funcs: list[str] | None):
    """(node path, description) of every mutation site inside ``funcs`` (None: everywhere)."""
    scopes = []

    def walk(node, qual):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.ClassDef)):
                q = f"{qual}.{child.name}" if qual else child.name
                if isinstance(child, ast.FunctionDef) and (funcs is None or q in funcs):
                    scopes.append((q, child))
                walk(child, q)

    walk(tree, "")
    out = []
    for q, fn in scopes:
        for node in ast.walk(fn):
            if node is fn:
                continue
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
    env = dict(os.environ, PYTHONPATH=str(src_root), OPENBLAS_NUM_THREADS="1",
               MPLBACKEND="Agg")
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                            *tests], cwd=ROOT, env=env, capture_output=True, timeout=timeout)
        ok = p.returncode == 0
    except subprocess.TimeoutExpired:
        ok = False  # a mutant that hangs the tests is caught too
    return ok, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", default=None)
    ap.add_argument("--timeout", type=float, default=600.0, help="per test run (s)")
    ap.add_argument("--only", default=None,
                    help="comma-separated: run only targets whose path contains one of these")
    args = ap.parse_args(argv)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "src"
        shutil.copytree(ROOT / "src", src, ignore=shutil.ignore_patterns("__pycache__"))
        for path, funcs, tests in DEFAULT:
            if args.only and not any(w in path for w in args.only.split(",")):
                continue
            target = src / Path(path).relative_to("src")
            original = target.read_text()
            tree = ast.parse(original)
            target.write_text(ast.unparse(tree))
            ok, secs = _run_tests(src, tests, args.timeout)
            if not ok:
                print(f"{path}: the tests fail without any mutation; skipped", file=sys.stderr)
                target.write_text(original)
                continue
            n = len(_sites(tree, funcs))
            print(f"{path} ({', '.join(funcs) if funcs else 'all'}): {n} mutants, tests "
                  f"{' '.join(tests)} ({secs:.0f} s unmutated)", flush=True)
            for i in range(n):
                code, desc = _mutate(tree, i, funcs)
                target.write_text(code)
                survived, secs = _run_tests(src, tests, args.timeout)
                results.append({"file": path, "mutant": desc, "killed": not survived,
                                "seconds": secs})
                print(f"  {'survived' if survived else 'killed  '} {desc} ({secs:.0f} s)",
                      flush=True)
            target.write_text(original)
    print()
    print("| file | mutants | killed | score |")
    print("|---|---:|---:|---:|")
    for path in dict.fromkeys(r["file"] for r in results):
        rs = [r for r in results if r["file"] == path]
        k = sum(r["killed"] for r in rs)
        print(f"| {path} | {len(rs)} | {k} | {k / len(rs):.0%} |")
    k = sum(r["killed"] for r in results)
    if results:
        print(f"| all | {len(results)} | {k} | {k / len(results):.0%} |")
    for r in results:
        if not r["killed"]:
            print(f"survivor: {r['file']} {r['mutant']}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
