#!/usr/bin/env bash
# The one-hour soak and fault run of the live path (`icaps soak`, src/app/soak.rs): the release
# binary, the synthetic camera behind the driver interface, faults injected on a fixed schedule.
#
#   scripts/soak.sh [MINUTES]        (default 60)
#
# Prints the resident memory every 30 s and, at the end, what was injected, seen and recovered;
# the whole output is kept in out/soak/soak.log. Exits non-zero when memory grew more than
# 1 MiB after the warm-up or a fault was not recovered.
set -euo pipefail
cd "$(dirname "$0")/.."
MINUTES="${1:-60}"
cargo build --release --bin icaps
mkdir -p out/soak
target/release/icaps soak --minutes "$MINUTES" --out out/soak 2>&1 | tee out/soak/soak.log
exit "${PIPESTATUS[0]}"
