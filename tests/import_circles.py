#!/usr/bin/env python3
"""Import circles between the files of a crate: exits 1 when a file imports (through
`crate::...`, `super::...` or `self::...` paths, in `use` items or inline) a file that
imports it back, directly or around a loop.

Each path goes to the file of the longest module prefix it names (`crate::bag::BagError`
is `bag/mod.rs` even when that file only re-exports it). `mod` declarations are not
imports; an inline `mod tests { use super::*; }` imports its own file.

Usage: python3 tests/import_circles.py [CRATE_SRC_DIR ...]   (default: msgs, node, tests)
"""
import os
import re
import sys

DEFAULT = ["msgs/src", "node/src", "tests/src"]


def modules(src):
    """Module path (tuple) -> file, for every file module under `src`."""
    out = {}
    for root, _, files in os.walk(src):
        for f in files:
            if not f.endswith(".rs"):
                continue
            rel = os.path.relpath(os.path.join(root, f), src)
            parts = rel[:-3].split(os.sep)
            if parts[0] == "bin":
                continue  # binaries are crates of their own
            if parts[-1] in ("mod", "lib", "main"):
                parts = parts[:-1]
            out[tuple(parts)] = os.path.join(root, f)
    return out


def strip_comments(text):
    """The code without comments and with string and char literals emptied."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif text.startswith("/*", i):
            depth, i = 1, i + 2
            while i < n and depth:
                if text.startswith("/*", i):
                    depth, i = depth + 1, i + 2
                elif text.startswith("*/", i):
                    depth, i = depth - 1, i + 2
                else:
                    i += 1
        elif re.match(r'b?r#*"', text[i : i + 8]) and (i == 0 or not text[i - 1].isalnum()):
            m = re.match(r'b?r(#*)"', text[i:])
            end = text.find('"' + m.group(1), i + m.end())
            out.append('""')
            i = n if end < 0 else end + 1 + len(m.group(1))
        elif c == '"':
            i += 1
            while i < n and text[i] != '"':
                i += 2 if text[i] == "\\" else 1
            out.append('""')
            i += 1
        elif c == "'":
            m = re.match(r"'(\\.[^']*|[^'\\])'", text[i:])
            if m:
                out.append("' '")
                i += m.end()
            else:  # a lifetime
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def expand(tree):
    """`a::{b, c::{d, e}}` -> [a::b, a::c::d, a::c::e]."""
    tree = tree.strip()
    i = tree.find("{")
    if i < 0:
        return [re.sub(r"\s+as\s+\w+$", "", tree)]
    prefix, body = tree[:i], tree[i + 1 : tree.rindex("}")]
    parts, depth, cur = [], 0, ""
    for ch in body:
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        depth += ch == "{"
        depth -= ch == "}"
        cur += ch
    parts.append(cur)
    out = []
    for p in parts:
        if p.strip():
            out += [prefix + q for q in expand(p)]
    return out


def paths_of(text):
    """(offset, path) of every crate/super/self path in the file."""
    found = []
    for m in re.finditer(r"\buse\s+([^;]+);", text):
        for p in expand(m.group(1)):
            found.append((m.start(), p.replace(" ", "").replace("\n", "")))
    for m in re.finditer(r"(?<![\w:])((?:crate|super|self)(?:::\w+)+)", text):
        found.append((m.start(), m.group(1)))
    return found


def inline_depth(text, offset):
    """How many inline `mod x { ... }` blocks enclose `offset`."""
    depth, stack = 0, []
    for m in re.finditer(r"\bmod\s+\w+\s*\{|\{|\}", text[:offset]):
        tok = m.group(0)
        if tok.startswith("mod"):
            stack.append(True)
            depth += 1
        elif tok == "{":
            stack.append(False)
        elif stack:
            if stack.pop():
                depth -= 1
    return depth


def resolve(mods, here, path, depth):
    parts = path.split("::")
    if parts[0] == "crate":
        base, rest = (), parts[1:]
    else:
        base = list(here)
        # An inline module sits one level below its file.
        base += ["<inline>"] * depth
        while parts and parts[0] in ("super", "self"):
            if parts[0] == "super":
                base = base[:-1]
            parts = parts[1:]
        base = tuple(x for x in base if x != "<inline>")
        rest = parts
    best = base if base in mods else None
    for i in range(1, len(rest) + 1):
        cand = base + tuple(rest[:i])
        if cand in mods:
            best = cand
    return best


def circles(src):
    mods = modules(src)
    edges = {m: set() for m in mods}
    for mod, path in mods.items():
        text = strip_comments(open(path, encoding="utf-8").read())
        for off, p in paths_of(text):
            target = resolve(mods, mod, p, inline_depth(text, off))
            if target is not None and target != mod:
                edges[mod].add(target)
    # Tarjan's strongly connected components.
    index, low, stack, on, sccs, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                sccs.append(comp)

    sys.setrecursionlimit(10000)
    for v in sorted(mods):
        if v not in index:
            visit(v)
    return [sorted(mods[m] for m in comp) for comp in sccs], sum(map(len, edges.values()))


def main():
    bad = False
    for src in sys.argv[1:] or DEFAULT:
        found, n = circles(src)
        print(f"{src}: {n} imports between files, {len(found)} circles")
        for comp in found:
            bad = True
            print("  circle: " + " <-> ".join(comp))
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
