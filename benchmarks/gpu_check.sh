#!/usr/bin/env bash
# GPU check: the code runs unchanged on a CUDA device. Installs the CUDA JAX wheel matching
# the installed jax (0.10.2: jax[cuda12]==0.10.2) into the current Python, then runs on the GPU
# the throughput and gradient benchmarks and the fidelity tests, and writes JSON to OUT.
#
#   bash benchmarks/gpu_check.sh [OUT]          (default OUT = out/gpu_check)
#   PYTHON=.venv/bin/python bash benchmarks/gpu_check.sh out/gpu_check
#   GPU_CHECK_NO_INSTALL=1 ...                  (the CUDA wheel is installed already)
#
# Writes OUT/devices.json (backend, devices, versions), OUT/core_speed.json (forward
# throughput B = 1 … 16384 and gradient/forward; python benchmarks/core_speed.py), OUT/grad_memory.json
# (the tuning gradient, 1024 scenarios × 30 s), OUT/fidelity.xml (pytest's JUnit report of the
# model and simulation tests) and OUT/gpu_check.json (what ran, exit codes, seconds, pass/fail counts).
# Every step is bounded by `timeout`; a failed step is recorded and the next one still runs.
set -u
OUT=${1:-out/gpu_check}
PY=${PYTHON:-python3}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$OUT"
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
unset XLA_FLAGS JAX_NUM_CPU_DEVICES
STEPS="$OUT/steps.txt"; : > "$STEPS"

step() {  # step NAME TIMEOUT_S CMD...: run, record "NAME rc seconds"
    local name=$1 limit=$2; shift 2
    local t0=$(date +%s)
    echo "== $name: $*"
    timeout "$limit" "$@"; local rc=$?
    echo "$name $rc $(( $(date +%s) - t0 ))" >> "$STEPS"
}

if [ -z "${GPU_CHECK_NO_INSTALL:-}" ]; then
    JAXV=$("$PY" -c "import jax; print(jax.__version__)")
    step install 900 "$PY" -m pip install --quiet "jax[cuda12]==$JAXV"
fi
step devices 120 "$PY" - "$OUT/devices.json" <<'PYEOF'
import json, sys
import jax
info = {"backend": jax.default_backend(), "devices": [str(d) for d in jax.devices()],
        "jax": jax.__version__, "jaxlib": __import__("jaxlib").__version__}
json.dump(info, open(sys.argv[1], "w"), indent=2)
print(info)
sys.exit(0 if info["backend"] == "gpu" else 1)   # the checks below are only meaningful on a GPU
PYEOF
# throughput and gradient/forward (one GPU: no cache tiles, no fusion barriers, one shard)
step core_speed 1800 "$PY" "$ROOT/benchmarks/core_speed.py" --out "$OUT" --skip compile,devices,flops
step grad_memory 1800 "$PY" -m benchmarks.grad_memory --sizes 1024x30 --repeat 2 --out "$OUT/grad_memory.json"
# fidelity: closed form vs Lagrangian, simulator vs independent references, friction vs a stiff solver
step fidelity 2400 "$PY" -m pytest -q -p no:cacheprovider "$ROOT/tests/test_dynamics.py" "$ROOT/tests/test_simulate.py" \
    "$ROOT/tests/test_friction.py" "$ROOT/tests/test_scenarios_from_arrays.py" --junitxml "$OUT/fidelity.xml"

"$PY" - "$OUT" <<'PYEOF'
import json, os, sys
import xml.etree.ElementTree as ET
out = sys.argv[1]
steps = {}
for line in open(os.path.join(out, "steps.txt")):
    name, rc, sec = line.split()
    steps[name] = {"exit_code": int(rc), "seconds": int(sec)}
body = {"steps": steps, "all_passed": all(s["exit_code"] == 0 for s in steps.values())}
for name in ("devices.json", "core_speed.json", "grad_memory.json"):
    p = os.path.join(out, name)
    if os.path.exists(p):
        body[name[:-5]] = json.load(open(p))
x = os.path.join(out, "fidelity.xml")
if os.path.exists(x):
    s = ET.parse(x).getroot()
    s = s if s.tag == "testsuite" else s.find("testsuite")
    body["fidelity"] = {k: int(s.get(k, 0)) for k in ("tests", "failures", "errors", "skipped")}
json.dump(body, open(os.path.join(out, "gpu_check.json"), "w"), indent=2, default=str)
print(json.dumps({k: body[k] for k in ("steps", "all_passed")}, indent=2))
sys.exit(0 if body["all_passed"] else 1)
PYEOF
