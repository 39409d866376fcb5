"""`make wheelhouse`: every dependency as a wheel for an offline node of another Python version.

Cluster GPU nodes often have no network and another Python (e.g. 3.12). This resolves the exact
versions installed here (`pip freeze`), downloads binary wheels for the target Python and platform,
and builds the few pure-Python packages that PyPI ships only as source (e.g. antlr4-python3-runtime)
into universal wheels. torch is left out unless asked for (GPU nodes bring their own CUDA build).

    python -m sweeps.operations.wheelhouse --python 3.12 --out wheelhouse/py3.12 [--with torch==2.13.0]
    # on the node:
    pip install --no-index --find-links wheelhouse/py3.12 -r wheelhouse/py3.12/requirements.txt
    pip install --no-index --no-deps wheelhouse/py3.12/ccfdm_suite-*.whl
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sweeps.operations.wheels import OLDEST_GLIBC, build_project_wheel, pip, platform_tags

SKIP = ("torch", "ccfdm-suite", "ccfdm_suite", "nvidia-", "triton", "pip", "setuptools", "wheel")


def frozen_requirements() -> list[str]:
    out = pip("freeze", "--exclude-editable").stdout.splitlines()
    return [line for line in out if "==" in line and not line.lower().startswith(SKIP)]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--python", default="3.12", help="target Python version, e.g. 3.12")
    p.add_argument("--out", type=Path, default=None, help="default: wheelhouse/py<python>")
    p.add_argument("--with", dest="extra", nargs="*", default=[], help="extra requirements, e.g. torch==2.13.0")
    p.add_argument("--glibc", default=OLDEST_GLIBC, help=f"the oldest glibc of the nodes (default {OLDEST_GLIBC})")
    args = p.parse_args(argv)
    out = args.out or Path("wheelhouse") / f"py{args.python}"
    out.mkdir(parents=True, exist_ok=True)
    reqs = frozen_requirements() + list(args.extra)
    (out / "requirements.txt").write_text("\n".join(r for r in reqs if not r.startswith("torch")) + "\n")
    target = ["--only-binary=:all:", "--python-version", args.python, "--implementation", "cp"]
    for plat in platform_tags(args.glibc):
        target += ["--platform", plat]
    failed = []
    for req in reqs:
        got = pip("download", "-q", "--no-deps", "-d", str(out), *target, req)
        if got.returncode == 0:
            continue
        built = pip("wheel", "-q", "--no-deps", "-w", str(out), req)  # sdist-only: fine if pure Python
        built_ok = built.returncode == 0 and any(out.glob(f"{req.split('==')[0].replace('-', '_')}*-py3-none-any.whl"))
        if not built_ok:
            failed.append(req)
    try:
        build_project_wheel(out, isolated=True)
    except RuntimeError:
        failed.append("ccfdm-suite (this project)")
    print(f"{len(reqs) - len(failed)} of {len(reqs)} requirements as wheels in {out}")
    if failed:
        print("no wheel for Python " + args.python + ": " + ", ".join(failed), file=sys.stderr)
        return 1
    print(f"offline install: pip install --no-index --find-links {out} -r {out}/requirements.txt && "
          f"pip install --no-index --no-deps {out}/ccfdm_suite-*.whl")
    return 0


if __name__ == "__main__":
    sys.exit(main())
