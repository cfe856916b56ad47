#!/usr/bin/env python3
"""Finds import circles between the source files of each crate.

A file imports another when it names a path into it: `use crate::a::b`, `use super::x`,
or such a path written inline (`crate::backend::default_device()`), groups expanded
(`use crate::{a, b::{c, d}}`). A path resolves to the deepest module file that exists
(`crate::a::b::Thing` is `a/b.rs` if there is one, else `a.rs` or `a/mod.rs`). Inline
modules (`mod tests { use super::*; }`) belong to their file. Every strongly connected
set of more than one file is a circle, printed with one loop through it.

Usage: import_cycles.py CRATE_SRC_DIR...   (exit status 1 if any circle is found)
"""
import os
import re
import sys

COMMENT = re.compile(r"//[^\n]*|/\*.*?\*/", re.S)
STRING = re.compile(r'r#*"(?:.|\n)*?"#*|"(?:\\.|[^"\\])*"')
USE = re.compile(r"\buse\s+([^;]+);")
INLINE = re.compile(r"\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)+)")
INLINE_MOD = re.compile(r"\bmod\s+([A-Za-z_][A-Za-z0-9_]*)\s*\{")


def expand(tree):
    """`a::{b, c::{d}}` -> ["a::b", "a::c::d"]."""
    tree = tree.strip()
    depth = 0
    for i, ch in enumerate(tree):
        if ch == "{":
            if depth == 0:
                prefix, inner, rest = tree[:i], tree[i + 1 :], None
                d = 1
                for j, c in enumerate(inner):
                    d += c == "{"
                    d -= c == "}"
                    if d == 0:
                        inner, rest = inner[:j], inner[j + 1 :]
                        break
                parts, d, start = [], 0, 0
                for j, c in enumerate(inner):
                    d += c == "{"
                    d -= c == "}"
                    if c == "," and d == 0:
                        parts.append(inner[start:j])
                        start = j + 1
                parts.append(inner[start:])
                out = []
                for p in parts:
                    if p.strip():
                        out += [prefix + e for e in expand(p)]
                return out
            depth += 1
    return [re.sub(r"\s+as\s+\w+$", "", tree).replace(" ", "")]


def module_files(src):
    """{module path tuple: file} for one crate's src dir (lib.rs/main.rs and bins are roots)."""
    files = {}
    for root, _, names in os.walk(src):
        for name in names:
            if not name.endswith(".rs"):
                continue
            rel = os.path.relpath(os.path.join(root, name), src)
            parts = rel[:-3].split(os.sep)
            if parts[0] == "bin" or parts in (["lib"], ["main"]):
                # binaries are roots of their own crates: they cannot be imported
                key = ("<bin>",) + tuple(parts) if parts[0] == "bin" else ()
            elif parts[-1] == "mod":
                key = tuple(parts[:-1])
            else:
                key = tuple(parts)
            files[key] = os.path.join(src, rel)
    return files


def resolve(files, module, path):
    """The file a path names, from inside `module` (a tuple), or None outside the crate."""
    segs = path.split("::")
    head, tail = segs[0], segs[1:]
    if head == "crate":
        base = []
    elif head in ("super", "self"):
        base = list(module)
        while head in ("super", "self"):
            if head == "super":
                if not base:
                    return None
                base.pop()
            head, tail = (tail[0], tail[1:]) if tail else ("", [])
        tail = [head] + tail if head else tail
    elif module + (head,) in files:
        # a `use` path may start at a child module (`use cdr::to_cdr` in lib.rs)
        base, tail = list(module), [head] + tail
    else:
        return None
    full = base + [t for t in tail if t not in ("*",)]
    for n in range(len(full), -1, -1):
        key = tuple(full[:n])
        if key in files:
            return files[key]
    return None


def imports(files, key, path):
    text = STRING.sub('""', COMMENT.sub("", open(path, encoding="utf-8").read()))
    # the module each offset is in: inline `mod x { ... }` blocks nest below the file's
    spans = []
    for m in INLINE_MOD.finditer(text):
        depth, i = 1, m.end()
        while i < len(text) and depth:
            depth += text[i] == "{"
            depth -= text[i] == "}"
            i += 1
        spans.append((m.start(), i, m.group(1)))

    def module_at(pos):
        mod = list(key) if key and key[0] != "<bin>" else []
        for start, end, name in spans:
            if start <= pos < end:
                mod.append(name)
        return tuple(mod)

    found = set()
    for m in USE.finditer(text):
        for p in expand(m.group(1)):
            target = resolve(files, module_at(m.start()), p.lstrip(":"))
            if target:
                found.add(target)
    for m in INLINE.finditer(text):
        target = resolve(files, module_at(m.start()), m.group(1) + m.group(2))
        if target:
            found.add(target)
    found.discard(path)
    return found


def circles(graph):
    """Strongly connected components with more than one file (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in list(graph):
        if v not in index:
            visit(v)
    return out


def loop_through(graph, comp):
    """One loop inside a component, for the message: start at its first file."""
    comp = set(comp)
    start = min(comp)
    prev, queue = {start: None}, [start]
    while queue:
        v = queue.pop(0)
        for w in sorted(graph[v]):
            if w == start:
                path = [v]
                while prev[path[-1]] is not None:
                    path.append(prev[path[-1]])
                return list(reversed(path)) + [start]
            if w in comp and w not in prev:
                prev[w] = v
                queue.append(w)
    return sorted(comp)


def main(dirs):
    bad = 0
    for src in dirs:
        files = module_files(src)
        graph = {f: imports(files, k, f) for k, f in files.items()}
        for comp in circles(graph):
            bad += 1
            print("import circle: " + " -> ".join(loop_through(graph, comp)))
        print(f"{src}: {len(files)} files, {sum(len(v) for v in graph.values())} imports")
    if bad:
        print(f"{bad} import circle(s)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
