#!/usr/bin/env python3
"""The house's shape, checked in CI (#17): no import cycle between the top-level modules
of a crate (`crate::a` used in b and `crate::b` in a, directly or around a loop; test
modules and comments left out), and no Rust source file longer than LIMIT lines.
Prints what it finds and exits 1 when anything is wrong."""
import glob
import os
import re
import sys

LIMIT = 650  # "files stay under ~600 lines"


def modules(src):
    uses = {}
    for f in glob.glob(os.path.join(src, "**", "*.rs"), recursive=True):
        top = os.path.relpath(f, src).split(os.sep)[0].removesuffix(".rs")
        if top in ("lib", "main", "bin"):
            continue
        text = open(f, encoding="utf-8").read().split("#[cfg(test)]")[0]
        text = "\n".join(l for l in text.splitlines() if not l.lstrip().startswith("//"))
        uses.setdefault(top, set()).update(m for m in re.findall(r"\bcrate::(\w+)", text) if m != top)
    return {m: {u for u in us if u in uses} for m, us in uses.items()}


def cycles(graph):
    found = set()

    def walk(node, path):
        for n in sorted(graph[node]):
            if n in path:
                loop = path[path.index(n):]
                k = loop.index(min(loop))
                found.add(tuple(loop[k:] + loop[:k]))
            elif len(path) < len(graph):
                walk(n, path + [n])

    for m in graph:
        walk(m, [m])
    return sorted(found)


def main():
    bad = []
    for src in sorted(glob.glob("crates/*/src")) + ["python/src"]:
        for loop in cycles(modules(src)):
            bad.append(f"{src}: import cycle {' → '.join(loop + (loop[0],))}")
    for f in sorted(glob.glob("crates/**/*.rs", recursive=True) + glob.glob("python/src/**/*.rs", recursive=True)):
        n = sum(1 for _ in open(f, encoding="utf-8"))
        if n > LIMIT:
            bad.append(f"{f}: {n} lines (limit {LIMIT})")
    for b in bad:
        print(b)
    print(f"layout: {'ok' if not bad else f'{len(bad)} problem(s)'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
