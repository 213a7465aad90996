#!/usr/bin/env python3
"""The longest Rust functions in a folder (from the fn line to its closing brace), longest first.

Usage: scripts/fn-lengths.py [DIR (default src)] [ROWS (default 30)]
"""
import re, sys, pathlib
root = sys.argv[1] if len(sys.argv) > 1 else "src"
n = int(sys.argv[2]) if len(sys.argv) > 2 else 30
out = []
for p in pathlib.Path(root).rglob("*.rs"):
    lines = p.read_text().splitlines()
    i = 0
    while i < len(lines):
        m = re.match(r'\s*(pub(\([^)]*\))?\s+)?(const\s+)?(async\s+)?(unsafe\s+)?(extern\s+"C"\s+)?fn\s+(\w+)', lines[i])
        if m:
            depth = 0; started = False; j = i
            while j < len(lines):
                s = re.sub(r'"(\\.|[^"\\])*"', '""', lines[j]); s = re.sub(r"//.*", "", s)
                s = re.sub(r"'(\\.|[^'\\])'", "''", s)
                for ch in s:
                    if ch == '{': depth += 1; started = True
                    elif ch == '}': depth -= 1
                if started and depth <= 0: break
                if not started and s.rstrip().endswith(';'): break
                j += 1
            if started: out.append((j - i + 1, f"{p}:{i+1}", m.group(7)))
        i += 1
out.sort(reverse=True)
for l, loc, name in out[:n]: print(l, loc, name)
print("over 150:", sum(1 for o in out if o[0] >= 150), " over 100:", sum(1 for o in out if o[0] > 100))
