#!/usr/bin/env python3
"""Compares two report folders file by file: for CSV and Markdown tables it names the columns
whose cells differ, for JSON the keys, for other text the lines. Columns, keys and lines that
carry wall-clock figures (µs, seconds, wall time, × real time, throughput) are expected to
differ; the exit status is 1 when anything else does.

    report-diff.py BEFORE AFTER
"""
import json
import os
import re
import sys

TIMING = re.compile(
    r"µs|\bus\b|_us|\bms\b|_ms|seconds|_s\b|\bs\)|\(s\)|wall|time|real time|per_s|/s\b|"
    r"gflop|throughput|jtj|frames / wall|fit_s|sim s|× real",
    re.IGNORECASE,
)


def timing(name):
    return bool(TIMING.search(name))


def cells(line):
    return [c.strip() for c in line.strip().strip("|").split("|")]


def diff_csv(a, b):
    la, lb = a.splitlines(), b.splitlines()
    if len(la) != len(lb) or la[:1] != lb[:1]:
        return {"(rows or header)"}
    head = la[0].split(",")
    cols = set()
    for ra, rb in zip(la[1:], lb[1:]):
        ca, cb = ra.split(","), rb.split(",")
        if len(ca) != len(cb):
            cols.add("(row shape)")
            continue
        for k, (x, y) in enumerate(zip(ca, cb)):
            if x != y:
                cols.add(head[k] if k < len(head) else f"column {k}")
    return cols


def diff_md(a, b):
    la, lb = a.splitlines(), b.splitlines()
    if len(la) != len(lb):
        return {"(line count)"}
    out = set()
    header = None
    for x, y in zip(la, lb):
        table = x.startswith("|") and y.startswith("|")
        if table and header is None:
            header = cells(x)
        if not table:
            header = None
        if x == y:
            continue
        if table:
            cx, cy = cells(x), cells(y)
            if len(cx) != len(cy):
                out.add("(table row shape)")
                continue
            for k, (p, q) in enumerate(zip(cx, cy)):
                if p != q:
                    name = header[k] if header and k < len(header) else f"column {k}"
                    out.add(f"table column '{name}'")
        else:
            out.add(f"line: {y[:160]}")
    return out


def flatten(v, path=""):
    if isinstance(v, dict):
        for k, w in v.items():
            yield from flatten(w, f"{path}.{k}")
    elif isinstance(v, list):
        for i, w in enumerate(v):
            yield from flatten(w, f"{path}[{i}]")
    else:
        yield path, v


def diff_json(a, b):
    fa, fb = dict(flatten(json.loads(a))), dict(flatten(json.loads(b)))
    if fa.keys() != fb.keys():
        return {"(keys)"}
    return {re.sub(r"\[\d+\]", "[]", k) for k in fa if fa[k] != fb[k]}


def main(before, after):
    bad = False
    names = set()
    for root in (before, after):
        for d, _, fs in os.walk(root):
            for f in fs:
                if not f.startswith("."):
                    names.add(os.path.relpath(os.path.join(d, f), root))
    for rel in sorted(names):
        pa, pb = os.path.join(before, rel), os.path.join(after, rel)
        if not (os.path.isfile(pa) and os.path.isfile(pb)):
            print(f"{rel}: only on one side")
            bad = True
            continue
        ra, rb = open(pa, "rb").read(), open(pb, "rb").read()
        if ra == rb:
            print(f"{rel}: identical")
            continue
        ext = os.path.splitext(rel)[1]
        try:
            a, b = ra.decode(), rb.decode()
        except UnicodeDecodeError:
            print(f"{rel}: DIFFERS (binary)")
            bad = True
            continue
        if ext == ".csv":
            what = diff_csv(a, b)
        elif ext == ".md":
            what = diff_md(a, b)
        elif ext == ".json":
            what = diff_json(a, b)
        else:
            what = {"(content)"}
        other = sorted(w for w in what if not timing(w))
        if other:
            bad = True
            print(f"{rel}: DIFFERS beyond timings: {'; '.join(other)}")
        else:
            print(f"{rel}: differs in timings only: {'; '.join(sorted(what))}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
