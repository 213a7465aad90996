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
import struct
import sys

TIMING = re.compile(
    r"µs|\bus\b|_us|\bms\b|_ms|seconds|_s\b|\bs\)|\(s\)|wall|time|real time|per_s|/s\b|"
    r"gflop|throughput|jtj|frames / wall|fit_s|sim s|× real",
    re.IGNORECASE,
)


# A duration or rate inside a cell or line: "2.2 s", "0.4 ms", "38 µs", "1.25× real time".
DURATION = re.compile(
    r"[-+\d.e]+ ?(s|ms|µs)\b|[-+\d.e]+ ?× real time|[-+\d.e]+×|[-+\d.e]+ GFLOP/s"
)


def same_but_durations(x, y):
    return DURATION.sub("", x) == DURATION.sub("", y)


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
                    if same_but_durations(p, q):
                        out.add(f"wall times in table column '{name}'")
                    else:
                        out.add(f"table column '{name}'")
        elif same_but_durations(x, y):
            out.add("wall times in a line")
        else:
            out.add(f"line: {y[:160]}")
    return out


def flatten(v, path=""):
    # A string holding JSON (a schema file's metadata) is compared by its contents.
    if isinstance(v, str) and v[:1] in "[{":
        try:
            v = json.loads(v)
        except ValueError:
            pass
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


def diff_safetensors(a, b):
    """The tensors byte for byte, the header (metadata included) key by key."""
    def split(raw):
        n = struct.unpack("<Q", raw[:8])[0]
        return raw[8 : 8 + n].decode(), raw[8 + n :]

    (ha, da), (hb, db) = split(a), split(b)
    out = diff_json(ha, hb)
    if da != db:
        out.add("(tensor data)")
    return out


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
        if ext == ".safetensors":
            what = diff_safetensors(ra, rb)
            other = sorted(w for w in what if not timing(w))
            bad |= bool(other)
            verdict = "DIFFERS beyond timings" if other else "differs in timings only"
            print(f"{rel}: {verdict}: {'; '.join(other or sorted(what))}")
            continue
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
