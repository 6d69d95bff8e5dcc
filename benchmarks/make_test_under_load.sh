#!/usr/bin/env bash
# `make test` on a fresh clone with four CPU hogs on the machine (twice the cores of a 2-core
# box): the load every test must bear. The hogs are bounded (timeout) and killed at the end.
#   bash benchmarks/make_test_under_load.sh [HOGS]      -> prints the exit status and seconds
set -u
hogs=${1:-4}
repo=$(cd "$(dirname "$0")/.." && pwd)
dir=$(mktemp -d /tmp/episervo-load-XXXXXX)
git clone -q "$repo" "$dir/clone" && cd "$dir/clone" || exit 2
pids=""
for _ in $(seq "$hogs"); do timeout 3600 python3 -c "while True: pass" & pids="$pids $!"; done
start=$(date +%s)
bash .ci/run > "$dir/make-test.log" 2>&1
rc=$?
end=$(date +%s)
kill $pids 2>/dev/null
tail -n 20 "$dir/make-test.log"
echo "make test with $hogs CPU hogs: exit $rc in $((end - start)) s (log: $dir/make-test.log)"
exit $rc
