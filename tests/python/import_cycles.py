#!/usr/bin/env python3
"""Reports import circles between the source files of each library crate of the workspace.

A file imports another when it names an item through `crate::`, `super::`, `self::` or a
child module (in a `use` or inline in code); the edge goes to the file that defines the last
module in the path. Every strongly connected set of two or more files is a circle, printed
with one loop through it. Exits 1 if there is one.

    python3 tests/python/import_cycles.py            # every src/lib.rs below the repo root
    python3 tests/python/import_cycles.py model/data/src/lib.rs ...
"""

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
IDENT = r"[A-Za-z_][A-Za-z0-9_]*"


def strip(src):
    """Source without comments, string and char literals (same line numbers)."""
    out, i, n = [], 0, len(src)
    while i < n:
        c = src[i]
        if src.startswith("//", i):
            j = src.find("\n", i)
            i = n if j < 0 else j
        elif src.startswith("/*", i):
            depth, i = 1, i + 2
            while i < n and depth:
                if src.startswith("/*", i):
                    depth, i = depth + 1, i + 2
                elif src.startswith("*/", i):
                    depth, i = depth - 1, i + 2
                else:
                    out.append("\n" if src[i] == "\n" else "")
                    i += 1
        elif c == "r" and re.match(r'r#*"', src[i:]) and (i == 0 or not src[i - 1].isalnum()):
            m = re.match(r'r(#*)"', src[i:])
            end = src.find('"' + m.group(1), i + len(m.group(0)))
            end = n if end < 0 else end + 1 + len(m.group(1))
            out.append('""' + "\n" * src.count("\n", i, end))
            i = end
        elif c == '"':
            j = i + 1
            while j < n and src[j] != '"':
                j += 2 if src[j] == "\\" else 1
            out.append('""' + "\n" * src.count("\n", i, j))
            i = j + 1
        elif c == "'" and re.match(r"'(\\.[^']*|[^\\'])'", src[i:]):
            m = re.match(r"'(\\.[^']*|[^\\'])'", src[i:])
            out.append("' '")
            i += len(m.group(0))
        else:
            out.append(c)
            i += 1
    return "".join(out)


def expand_use(tree):
    """`a::{b, c::{d, e}}` -> ['a::b', 'a::c::d', 'a::c::e']."""
    tree = re.sub(r"\s+", "", tree)
    depth, parts, cur = 0, [], ""
    # split the top level on commas
    for ch in tree:
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    if cur:
        parts.append(cur)
    paths = []
    for p in parts:
        k = p.find("{")
        if k < 0:
            paths.append(re.sub(r"\bas\b.*", "", p))
            continue
        prefix, inner = p[:k], p[k + 1 : p.rfind("}")]
        for sub in expand_use(inner):
            paths.append(prefix + sub if sub != "self" else prefix.rstrip(":"))
    return paths


class Crate:
    def __init__(self, lib):
        self.lib = Path(lib).resolve()
        self.files = {}  # module path (tuple) -> file
        self.children = {}  # module path -> set of child names
        self.texts = {}  # file -> stripped source
        self.load(self.lib, ())

    def load(self, path, modpath):
        src = strip(path.read_text())
        self.texts[path] = src
        self.files[modpath] = path
        self.children.setdefault(modpath, set())
        base = path.parent if path.name in ("lib.rs", "main.rs", "mod.rs") else path.with_suffix("")
        stack = []  # (inline module path, brace depth at its opening)
        depth = 0
        path_attr = None
        for m in re.finditer(r'#\[path\s*=\s*""\]|\{|\}|\bmod\s+(' + IDENT + r")\s*([;{])", src):
            tok = m.group(0)
            cur = stack[-1][0] if stack else modpath
            if tok.startswith("#[path"):
                path_attr = True
            elif tok == "{":
                depth += 1
            elif tok == "}":
                depth -= 1
                if stack and depth == stack[-1][1]:
                    stack.pop()
            else:
                name, kind = m.group(1), m.group(2)
                child = cur + (name,)
                self.children.setdefault(cur, set()).add(name)
                if kind == "{":
                    self.files[child] = path
                    self.children.setdefault(child, set())
                    stack.append((child, depth))
                    depth += 1
                elif path_attr:
                    path_attr = None  # compiled from elsewhere: not this crate's file tree
                else:
                    sub = base.joinpath(*child[len(modpath) :])
                    f = sub.with_suffix(".rs") if sub.with_suffix(".rs").exists() else sub / "mod.rs"
                    if f.exists():
                        self.load(f, child)

    def module_at(self, path, src, pos, modpath):
        """The (inline) module path at byte `pos` of a file."""
        stack, depth = [], 0
        for m in re.finditer(r"\{|\}|\bmod\s+(" + IDENT + r")\s*\{", src[:pos]):
            tok = m.group(0)
            if tok == "{":
                depth += 1
            elif tok == "}":
                depth -= 1
                if stack and depth == stack[-1][1]:
                    stack.pop()
            else:
                stack.append((m.group(1), depth))
                depth += 1
        return modpath + tuple(name for name, _ in stack)

    def resolve(self, at, segs):
        if segs[0] == "crate":
            mod, rest = (), segs[1:]
        elif segs[0] == "super":
            mod, rest = at, segs
            while rest and rest[0] == "super":
                mod, rest = mod[:-1], rest[1:]
        elif segs[0] == "self":
            mod, rest = at, segs[1:]
        elif segs[0] in self.children.get(at, ()):
            mod, rest = at, segs
        else:
            return None  # another crate or a local name
        for s in rest:
            if s in self.children.get(mod, ()):
                mod = mod + (s,)
            else:
                break
        return self.files.get(mod)

    def edges(self):
        owner = {}
        for mp, f in self.files.items():
            if f not in owner or len(mp) < len(owner[f]):
                owner[f] = mp
        graph = {f: set() for f in self.texts}
        for f, src in self.texts.items():
            refs = []
            for m in re.finditer(r"\buse\s+([^;]+);", src):
                refs += [(m.start(), p) for p in expand_use(m.group(1))]
            for m in re.finditer(r"(?<![\w:$])(?:crate|super|self)(?:::" + IDENT + ")+", src):
                refs.append((m.start(), m.group(0)))
            for pos, p in refs:
                segs = [s for s in p.split("::") if s and s != "*"]
                if not segs:
                    continue
                at = self.module_at(f, src, pos, owner[f])
                target = self.resolve(at, segs)
                if target is not None and target != f:
                    graph[f].add(target)
        return graph


def cycles(graph):
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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
                out.append(comp)

    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def loop_through(graph, comp):
    """One loop through the first file of a strongly connected set (breadth first)."""
    comp = set(comp)
    start = min(comp)
    prev, frontier = {start: None}, [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & comp):
                if w == start:
                    path = [v]
                    while prev[path[-1]] is not None:
                        path.append(prev[path[-1]])
                    return list(reversed(path)) + [start]
                if w not in prev:
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    return [start]


def main(args):
    libs = [Path(a) for a in args] or sorted(
        p for p in ROOT.rglob("src/lib.rs") if "target" not in p.parts and "fuzz" not in p.parts
    )
    found = 0
    for lib in libs:
        crate = Crate(lib)
        graph = crate.edges()
        for comp in cycles(graph):
            found += 1
            loop = loop_through(graph, comp)
            more = f"  (+{len(comp) - len(loop) + 1} more files in the same knot)" if len(comp) > len(loop) - 1 else ""
            print(" -> ".join(str(p.relative_to(ROOT)) for p in loop) + more)
    print(f"{found} import circle(s) in {len(libs)} crate(s)")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
