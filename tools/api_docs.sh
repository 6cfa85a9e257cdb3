#!/usr/bin/env bash
# The API reference: HTML pages of the public packages (groups, reps, irreps, observables, rl, nn and the
# saved-symmetry reader behind morphsym.load_symmetry), built by pdoc from their docstrings (Google-style Args / Returns sections, reST roles).
# Any pdoc warning (an unreadable docstring, a broken include, a module that does not import) is an error.
# Usage: tools/api_docs.sh OUT_DIR   (PYTHON: the interpreter with morphsym and pdoc installed, default python)
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
out="${1:?usage: tools/api_docs.sh OUT_DIR}"
mkdir -p "$out"
cd "$repo"
"${PYTHON:-python}" - "$out" <<'PY'
import sys
import warnings
from pathlib import Path

import pdoc
import pdoc.render

MODULES = ["morphsym.groups", "morphsym.reps", "morphsym.irreps", "morphsym.observables", "morphsym.rl",
           "morphsym.nn", "morphsym.robots.spec"]
out = Path(sys.argv[1])
pdoc.render.configure(docformat="google", show_source=False, search=True)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    pdoc.pdoc(*MODULES, output_directory=out)
# warnings of pdoc or of morphsym's modules (not of the libraries they import)
ours = [w for w in caught if "/pdoc/" in w.filename or "/morphsym/" in w.filename]
for w in ours:
    print(f"api docs: {w.filename}:{w.lineno}: {w.category.__name__}: {w.message}", file=sys.stderr)
pages = sorted(out.rglob("*.html"))
if ours or not pages:
    sys.exit(f"api docs: {len(ours)} warning(s), {len(pages)} page(s) written")
print(f"api docs: {len(pages)} pages in {out}")
PY
