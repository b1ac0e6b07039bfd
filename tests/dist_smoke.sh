#!/usr/bin/env bash
# Build the sdist and the wheel, install each into a clean virtual environment (not the
# development one, and from outside the source tree so that nothing is imported from
# src/), and check that the installed package works: shipped scenarios and C templates
# are present as package data, a short scenario runs, and a controller exports to C.
#
# Usage: tests/dist_smoke.sh [PYTHON]   (PYTHON builds the packages; default .venv/bin/python)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PY=${1:-.venv/bin/python}
WORK=$(mktemp -d "${TMPDIR:-/tmp}/tdeadrc-dist.XXXXXX")
trap 'rm -rf "$WORK"' EXIT

echo "==> building sdist and wheel (python -m build)"
"$PY" -m build --outdir "$WORK/dist" "$ROOT" > "$WORK/build.log" 2>&1 \
    || { tail -40 "$WORK/build.log"; exit 1; }
ls "$WORK/dist"
sdist=$(ls "$WORK"/dist/tdeadrc-*.tar.gz)
wheel=$(ls "$WORK"/dist/tdeadrc-*.whl)

echo "==> checking the archives' contents"
"$PY" - "$sdist" "$wheel" <<'PYEOF'
import sys, tarfile, zipfile
sdist, wheel = sys.argv[1:]
s = tarfile.open(sdist).getnames()
w = zipfile.ZipFile(wheel).namelist()
need_sdist = ["LICENSE", "README.md", "pyproject.toml", "CITATION.cff", "CHANGELOG.md"]
for name in need_sdist:
    assert any(n.endswith("/" + name) and n.count("/") == 1 for n in s), f"sdist lacks {name}"
toml = [n for n in w if n.startswith("tdeadrc/") and n.endswith(".toml")]
tmpl = [n for n in w if n.startswith("tdeadrc/") and n.endswith(".in")]
lic = [n for n in w if n.endswith(".dist-info/licenses/LICENSE") or n.endswith(".dist-info/LICENSE")]
assert len(toml) >= 10, f"wheel ships {len(toml)} scenario files"
assert len(tmpl) >= 4, f"wheel ships {len(tmpl)} C templates"
assert lic, "wheel lacks LICENSE"
assert not [n for n in w if "__pycache__" in n], "wheel ships caches"
print(f"sdist: {len(s)} files; wheel: {len(w)} files, {len(toml)} scenarios, "
      f"{len(tmpl)} C templates, {lic[0]}")
PYEOF

ENV="$WORK/venv"
echo "==> installing the wheel and its dependencies into a clean virtual environment"
python3 -m venv "$ENV"
"$ENV/bin/python" -m pip install --disable-pip-version-check --progress-bar off -q "$wheel"

smoke() {  # $1: label of what is installed
    echo "==> smoke test of the installed $1"
    (
        cd "$WORK"  # not the source tree: the installed package must be the one imported
        where=$("$ENV/bin/python" -c "import tdeadrc, pathlib; print(pathlib.Path(tdeadrc.__file__).parent)")
        case "$where" in "$ROOT"/*) echo "imported from the source tree: $where"; exit 1;; esac
        "$ENV/bin/tdeadrc" --version
        "$ENV/bin/tdeadrc" list > list.txt
        grep -q '^paper-4.2 ' list.txt
        "$ENV/bin/tdeadrc" show paper-4.2 > /dev/null
        "$ENV/bin/tdeadrc" run fopdt --json > "run-$1.json"
        "$ENV/bin/python" - "run-$1.json" <<'PYEOF'
import json, sys
summary = json.load(open(sys.argv[1]))
runs = summary["runs"]
assert summary["scenario"] == "fopdt" and runs, summary
assert all(r["status"] == "converged" for r in runs), [(r["controller"], r["status"]) for r in runs]
print("run fopdt:", ", ".join(f"{r['controller']} {r['status']}" for r in runs))
PYEOF
        "$ENV/bin/tdeadrc" export paper-4.2 --controller TDE-ADRC --out "export-$1" > /dev/null
        test -s "export-$1/ctrl.c" && test -s "export-$1/ctrl.h" && test -s "export-$1/ctrl_replay.c"
        echo "export: $(ls "export-$1" | tr '\n' ' ')"
    )
}

smoke wheel
# the sdist in the same environment: its dependencies are the wheel's, already there
echo "==> building and installing the sdist in its place"
"$ENV/bin/python" -m pip install --disable-pip-version-check --progress-bar off -q \
    --force-reinstall --no-deps "$sdist"
smoke sdist
echo "==> dist check passed"
