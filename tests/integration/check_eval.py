#!/usr/bin/python3
"""Asserts conditions on an ici-eval --json report.

usage: check_eval.py REPORT.json 'EXPR' ['EXPR'...]

Each EXPR is a Python expression over the report's top-level keys (ours, sgbm, ...) and the helper
step(report_side, name) -> step dict. Every expression is printed with its value, so a failing
ctest log shows the numbers behind it.
"""
import json
import math
import sys


class D(dict):
    __getattr__ = dict.__getitem__


def wrap(v):
    if isinstance(v, dict):
        return D({k: wrap(x) for k, x in v.items()})
    if isinstance(v, list):
        return [wrap(x) for x in v]
    return v


def main():
    report = wrap(json.load(open(sys.argv[1])))

    def step(side, name):
        for s in side["steps"]:
            if s["name"] == name:
                return D(s)
        raise KeyError(name)

    env = dict(report)
    env.update(step=step, math=math, abs=abs, min=min, max=max)
    failed = 0
    for expr in sys.argv[2:]:
        try:
            ok = bool(eval(expr, {}, env))
        except Exception as e:  # a missing key is a failure, named
            print(f"ERROR  {expr}: {e!r}")
            failed += 1
            continue
        print(f"{'ok   ' if ok else 'FAIL '} {expr}")
        failed += not ok
    print(f"{len(sys.argv) - 2 - failed} passed, {failed} failed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
