#!/usr/bin/env bash
# The package as a user gets it: build the sdist and, from it, the wheel; install
# only the wheel into a fresh venv; run the commands from an empty folder far
# from the checkout (the packaged config, DBC, region table and unit must be
# found inside the installed package).
#   stabmon run --demo for 10 s, check-config of the packaged default,
#   simulate a log + replay it, build-table on a tiny grid, the unit file.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PY="${PY:-python3}"
WORK="$(mktemp -d /tmp/stabmon-wheel.XXXXXX)"
trap 'rm -rf "$WORK"' EXIT
step() { printf '\n== wheel check: %s\n' "$*"; }

step "build sdist and wheel (wheel made from the sdist)"
"$PY" -m venv "$WORK/build-env"
"$WORK/build-env/bin/python" -m pip install -q --upgrade pip build
# build from a clean export of the tree, so nothing the checkout has lying around gets in
git -C "$ROOT" ls-files -z | (cd "$ROOT" && tar --null -T - -cf -) | (mkdir -p "$WORK/src" && tar -C "$WORK/src" -xf -)
"$WORK/build-env/bin/python" -m build -q --outdir "$WORK/dist" "$WORK/src"
ls -l "$WORK/dist"
for f in monitor/py.typed monitor/_data/config/default.yaml monitor/_data/dbc/stabmon.dbc \
         monitor/_data/config/regions_default.npz monitor/_data/config/systemd/stabmon.service \
         monitor/_data/config/examples/hyundai_2015_ccan.yaml monitor/_data/config/examples/regions_hyundai_2015.npz; do
    "$WORK/build-env/bin/python" - "$WORK"/dist/*.whl "$f" <<'EOF'
import sys, zipfile
names = zipfile.ZipFile(sys.argv[1]).namelist()
if sys.argv[2] not in names:
    sys.exit(f"wheel check: {sys.argv[2]} is not in {sys.argv[1]}")
EOF
done

step "install the wheel alone into a fresh venv"
"$PY" -m venv "$WORK/venv"
"$WORK/venv/bin/python" -m pip install -q --upgrade pip
"$WORK/venv/bin/python" -m pip install -q "$WORK"/dist/*.whl
S="$WORK/venv/bin/stabmon"
mkdir -p "$WORK/elsewhere"
cd "$WORK/elsewhere"

step "stabmon files"
"$S" files
test -s "$("$S" files --path systemd-unit)"

step "stabmon check-config (the packaged default)"
"$S" check-config
"$S" check-config "$("$S" files --path config)"

step "stabmon run --demo for 10 s"
"$S" run --demo --duration 10 --health-interval 5

step "stabmon simulate + replay"
"$S" simulate constant-radius --speed 40 --duration 6 --torque 400 --log drive.log
"$S" replay drive.log --out out --no-plots
test -s out/drive/cycles.csv && test -s out/drive/summary.json
# without the parquet extra, --parquet is a clear error (exit 2), not a traceback
set +e
"$S" replay drive.log --out out2 --parquet 2> parquet.err
rc=$?
set -e
test "$rc" = 2 && grep -q "pyarrow is not installed" parquet.err && ! grep -q Traceback parquet.err

step "stabmon build-table (tiny grid)"
cat > grid.yaml <<'EOF'
mu: [1.0]
speed_kmh: [40]
lateral_utilization: [0.2]
rear_utilization: [0.0]
bias_front: [0.5]
beta0_deg: [-4, 4]
r0_degps: [-6, 6]
beta0_step_deg: 4
r0_step_degps: 6
EOF
"$S" build-table --grid grid.yaml --out tiny.npz --workers 1 --no-progress
test -s tiny.npz
step "ok"
