#!/usr/bin/env python3
"""Module cycles inside each workspace crate (issue 30: "no module circle in any crate").

For every crate under crates/, each source file is a module (src/a.rs and src/a/mod.rs are
`a`, src/a/b.rs is `a::b`). A module depends on a sibling when its code names `crate::sibling`
(in `use` or inline paths) or, from inside a folder module, `super::sibling`. Edges are taken
between siblings of the same parent (the top-level modules of a crate, the modules of one
folder); a child's dependency on a sibling of its parent counts for the parent. Test code
(`#[cfg(test)] mod tests` to the end of the file, and tests/ benches/ folders) is left out:
tests may reach anywhere. Prints every strongly connected component with more than one
module and exits 1 if there is one.

    python3 tools/dev/module_cycles.py [crates/NAME ...]
    python3 tools/dev/module_cycles.py --self-test
"""
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def module_path(src: Path, f: Path):
    parts = list(f.relative_to(src).with_suffix("").parts)
    if parts[-1] in ("mod", "lib", "main"):
        parts = parts[:-1]
    return tuple(parts)


def strip_tests(text: str) -> str:
    m = re.search(r"#\[cfg\(test\)\]\s*(pub(\(crate\))?\s+)?mod\s+\w+\s*\{", text)
    text = text[: m.start()] if m else text
    # comments (doc links name modules without depending on them)
    return re.sub(r"//[^\n]*", "", text)


def deps(mod, text):
    """Absolute module paths this module's code names."""
    out = set()
    for m in re.finditer(r"\bcrate::((?:\w+::)*\w+)", text):
        out.add(tuple(m.group(1).split("::")))
    # super:: from mod: resolve relative to parent
    for m in re.finditer(r"\b((?:super::)+)((?:\w+::)*\w+)", text):
        ups = m.group(1).count("super::")
        base = mod[: len(mod) - ups] if ups <= len(mod) else ()
        out.add(base + tuple(m.group(2).split("::")))
    # `use crate::{a, b::c}` groups
    for m in re.finditer(r"\bcrate::\{([^;]*)\}", text):
        for item in re.split(r",", m.group(1)):
            item = item.strip().lstrip("{").strip()
            if item and re.match(r"\w", item):
                out.add(tuple(re.split(r"::", item.split("{")[0].strip(": "))))
    return out


def sccs(nodes, edges):
    index, low, stack, on, out, i = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = i[0]
        i[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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
            out.append(comp)

    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return out


def crate_cycles(crate: Path):
    src = crate / "src"
    mods = {}
    for f in sorted(src.rglob("*.rs")):
        mods[module_path(src, f)] = strip_tests(f.read_text())
    known = set(mods)
    edges = {}
    for mod, text in mods.items():
        for d in deps(mod, text):
            # the longest known module prefix of the named path
            while d and d not in known:
                d = d[:-1]
            if not d or d == mod:
                continue
            # lift both to children of their deepest common ancestor
            k = 0
            while k < min(len(mod), len(d)) and mod[k] == d[k]:
                k += 1
            if k == len(mod) or k == len(d):
                continue  # ancestor/descendant: a parent naming its child, or the reverse
            a, b = mod[: k + 1], d[: k + 1]
            edges.setdefault(a, set()).add(b)
    nodes = set(edges) | {b for v in edges.values() for b in v}
    return [sorted(c) for c in sccs(nodes, edges) if len(c) > 1], edges


def self_test():
    """A crate with a cycle (a -> b -> a, through `use` and an inline `super::` path) is found;
    one whose only back-reference is in its tests, a parent naming its child or a child its
    parent, is not."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        src = Path(d) / "c" / "src"
        (src / "f").mkdir(parents=True)
        (src / "lib.rs").write_text("mod a;\nmod b;\nmod f;\n")
        (src / "a.rs").write_text("use crate::b::B;\n")
        (src / "b.rs").write_text("pub struct B;\nfn g() { crate::a::x(); }\n")
        (src / "f" / "mod.rs").write_text("mod g;\nuse g::G;\n")
        (src / "f" / "g.rs").write_text("use super::*;\n")
        cycles, _ = crate_cycles(src.parent)
        assert cycles == [[("a",), ("b",)]], cycles
        (src / "b.rs").write_text("pub struct B;\n#[cfg(test)]\nmod tests { use crate::a::x; }\n")
        cycles, _ = crate_cycles(src.parent)
        assert cycles == [], cycles
    print("self-test passed")


def main():
    if sys.argv[1:] == ["--self-test"]:
        return self_test()
    crates = [Path(a) for a in sys.argv[1:]] or sorted((ROOT / "crates").iterdir())
    bad = 0
    for c in crates:
        if not (c / "src").is_dir():
            continue
        cycles, edges = crate_cycles(c)
        for comp in cycles:
            bad += 1
            names = ["::".join(m) for m in comp]
            print(f"{c.name}: cycle among {', '.join(names)}")
            for a in comp:
                for b in sorted(edges.get(a, ())):
                    if b in comp:
                        print(f"    {'::'.join(a)} -> {'::'.join(b)}")
    if bad:
        sys.exit(1)
    print("no module cycles")


if __name__ == "__main__":
    main()
