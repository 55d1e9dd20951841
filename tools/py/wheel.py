#!/usr/bin/env python3
"""Packs the `vservo` wheel from a cdylib cargo has already built.

`pip install ./crates/py` (maturin) is how a user installs the package; it runs cargo on the
package alone. CI instead builds the package's cdylib inside the workspace's one test build
(`cargo build --workspace --all-targets`), where cargo unifies features across the workspace:
a separate maturin build would select other features for ~30 shared dependencies (libc, syn,
log, ...) and compile most of the tree a second time. This script puts that artefact and the
Python sources into a standard wheel (PEP 427: the files, METADATA, WHEEL, entry_points.txt,
RECORD with sha256), with the metadata read from crates/py/pyproject.toml, so CI installs and
tests the same package layout maturin would produce.

    python3 tools/py/wheel.py --lib target/debug/lib_vservo.so --out /tmp/wheels
"""

import argparse
import base64
import hashlib
import pathlib
import sys
import tomllib
import zipfile

ROOT = pathlib.Path(__file__).resolve().parents[2]
PKG = ROOT / "crates" / "py"


def digest(data: bytes) -> str:
    return "sha256=" + base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lib", type=pathlib.Path, required=True, help="the built lib_vservo.so")
    ap.add_argument("--out", type=pathlib.Path, required=True, help="folder for the wheel")
    a = ap.parse_args()
    if not a.lib.is_file():
        print(f"{a.lib}: no such file (build the workspace first)", file=sys.stderr)
        return 1
    project = tomllib.loads((PKG / "pyproject.toml").read_text())["project"]
    version = tomllib.loads((ROOT / "Cargo.toml").read_text())["workspace"]["package"]["version"]
    name = project["name"]
    tag = "cp39-abi3-linux_x86_64"
    dist = f"{name}-{version}.dist-info"
    files = {}
    for src in sorted((PKG / "python" / name).rglob("*")):
        if src.is_file() and "__pycache__" not in src.parts and src.suffix != ".so":
            files[f"{name}/{src.relative_to(PKG / 'python' / name).as_posix()}"] = src.read_bytes()
    files[f"{name}/_vservo.abi3.so"] = a.lib.read_bytes()
    meta = [
        "Metadata-Version: 2.1",
        f"Name: {name}",
        f"Version: {version}",
        f"Summary: {project['description']}",
        f"License: {project['license']['text']}",
        f"Requires-Python: {project['requires-python']}",
    ]
    meta += [f"Requires-Dist: {d}" for d in project.get("dependencies", [])]
    for extra, deps in project.get("optional-dependencies", {}).items():
        meta.append(f"Provides-Extra: {extra}")
        meta += [f'Requires-Dist: {d}; extra == "{extra}"' for d in deps]
    files[f"{dist}/METADATA"] = ("\n".join(meta) + "\n").encode()
    files[f"{dist}/WHEEL"] = (
        f"Wheel-Version: 1.0\nGenerator: vservo tools/py/wheel.py\nRoot-Is-Purelib: false\nTag: {tag}\n"
    ).encode()
    eps = project.get("entry-points", {})
    if eps:
        text = "".join(
            f"[{group}]\n" + "".join(f"{k} = {v}\n" for k, v in entries.items()) + "\n"
            for group, entries in eps.items()
        )
        files[f"{dist}/entry_points.txt"] = text.encode()
    record = "".join(f"{p},{digest(d)},{len(d)}\n" for p, d in files.items())
    record += f"{dist}/RECORD,,\n"
    files[f"{dist}/RECORD"] = record.encode()
    a.out.mkdir(parents=True, exist_ok=True)
    wheel = a.out / f"{name}-{version}-{tag}.whl"
    tmp = wheel.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for p, d in files.items():
            info = zipfile.ZipInfo(p, date_time=(2024, 1, 1, 0, 0, 0))
            info.external_attr = (0o755 if p.endswith(".so") else 0o644) << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, d)
    tmp.replace(wheel)
    print(wheel)
    return 0


if __name__ == "__main__":
    sys.exit(main())
