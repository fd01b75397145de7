#!/usr/bin/env bash
# The CI regression run: the `ci` profile of every suite that has one, each checked against the
# committed reference in results/reference/ci/<suite>/. A regression (or a missing reference) fails.
# Updating a reference is deliberate: `harness check RUN --update-reference`, then commit it.
set -euo pipefail
cd "$(dirname "$0")/.."
HARNESS=${HARNESS:-.venv/bin/harness}
OUT=${CI_RUNS_DIR:-$(mktemp -d)/ci-runs}
suites=$(.venv/bin/python -c "
from pathlib import Path
from harness.catalog import SUITES
from harness.suite import load_suite
print(' '.join(n for n in SUITES.names() if 'ci' in load_suite(Path(SUITES.get(n))).profiles))")
for s in $suites; do
  echo "== suite $s, profile ci"
  "$HARNESS" run --suite "$s" --profile ci --out "$OUT/$s" --quiet
  "$HARNESS" check "$OUT/$s" --against results/reference/ci
done
