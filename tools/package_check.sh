#!/usr/bin/env bash
# The package as a user gets it: build the sdist and wheel, check their metadata, then in a clean venv
#   1. the light core only (the wheel with no extras, numpy<2): `import morphsym` imports no extra, none of
#      Pinocchio / MuJoCo / viser / matplotlib is installed, and the light-core tests of the unpacked sdist pass
#      (MORPHSYM_LIGHT_CORE=1 -m light);
#   2. the same wheel with the robots and viz extras (not editable), from another folder: identify, robots, a show
#      PNG, and load_symmetry + augmentation of the saved file.
# Usage: tools/package_check.sh [WORKDIR]   (default: a fresh temporary folder). Needs python3.11 and pip access.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="${1:-$(mktemp -d)}"
mkdir -p "$work"
cd "$work"
echo "package check in $work"
rm -rf dist sdist venv run
python3.11 -m venv venv
venv/bin/pip install -q --upgrade pip
venv/bin/pip install -q build twine
venv/bin/python -m build --sdist --wheel --outdir dist "$repo" >build.log 2>&1 || { cat build.log >&2; exit 1; }
venv/bin/python -m twine check --strict dist/*
wheel="$(ls dist/*.whl)"
sdist="$(ls dist/*.tar.gz)"
unzip -l "$wheel" >wheel.txt   # listed to files first: `| grep -q` would SIGPIPE the lister under pipefail
tar -tzf "$sdist" >sdist.txt
grep -q "licenses/LICENSE" wheel.txt || { echo "error: no LICENSE in the wheel" >&2; exit 1; }
grep -q "morphsym/py.typed" wheel.txt || { echo "error: no py.typed in the wheel" >&2; exit 1; }
for d in LICENSE tests/conftest.py tests/data/anymal_c.json docs/ARCHITECTURE.md tools/reference_venv.sh \
         benchmarks/layers.py; do
  grep -q "^morphsym-[^/]*/$d$" sdist.txt || { echo "error: the sdist lacks $d" >&2; exit 1; }
done

# 1. light core
rm -rf venv && python3.11 -m venv venv
venv/bin/pip install -q "torch==2.13.0"
venv/bin/pip install -q "$wheel" "numpy<2" pytest
for heavy in pinocchio mujoco viser matplotlib trimesh scipy example_robot_data rsl_rl onnx; do
  if venv/bin/python -c "import importlib.util, sys; sys.exit(importlib.util.find_spec('$heavy') is None)"; then
    echo "error: the light core installed $heavy" >&2
    exit 1
  fi
done
venv/bin/python -c "import numpy; assert numpy.__version__.startswith('1.'), numpy.__version__"
mkdir -p sdist && tar -xzf "$sdist" -C sdist
src="$(ls -d sdist/morphsym-*)"
rm -rf "$src/morphsym"  # the tests run against the installed wheel, not the sdist's sources
(cd "$src" && MORPHSYM_LIGHT_CORE=1 ../../venv/bin/python -m pytest -m light -q -p no:cacheprovider)
du -sh venv | awk '{print "light-core venv: " $1}'

# 2. the wheel with extras, used from another folder
venv/bin/pip install -q "${wheel}[robots,viz]"
mkdir -p run && cd run
../venv/bin/morphsym identify solo --no-progress --save solo.json >identify.txt
head -3 identify.txt
../venv/bin/morphsym robots --no-progress >/dev/null
../venv/bin/morphsym show solo --out solo.png >/dev/null
test -s solo.png
../venv/bin/python - <<'EOF'
import torch

import morphsym
from morphsym.observables import augment
from morphsym.rl import action_layout, obs_layout, symmetry_augmentation

sym = morphsym.load_symmetry("solo.json")
act = action_layout(sym, "joint_targets")
obs = obs_layout(sym, ["base_ang_vel", "projected_gravity", "joint_pos", "joint_vel", "last_actions"], action=act)
o, a = symmetry_augmentation(sym, obs, act)(obs=torch.randn(3, obs.dim), actions=torch.randn(3, act.dim))
assert o.shape == (12, obs.dim) and a.shape == (12, act.dim)
g = torch.tensor([1, 2, 3])
assert torch.allclose(augment(augment(a[:3], act.spec, g), act.spec, g), a[:3], atol=1e-6)  # involutions
print("load_symmetry + augmentation:", sym.group.name, tuple(o.shape))
EOF
cd .. && du -sh venv | awk '{print "robots+viz venv: " $1}'
echo "package check passed"
