#!/usr/bin/env bash
# Every benchmark of studies/ on one CUDA device, each under its own time limit, its log under $OUT (or
# ./gpu-bench). Usage: bash studies/run_gpu_benchmarks.sh [DEVICE] [NAME ...] (default: all of wear contact
# batch jax fe sensitivity diagnose; fe-run adds the 5-Mc FE and EF runs, whose FE contact is solved on the
# host). Prints the figures as it goes.
set -u
dev=${1:-cuda:0}
shift || true
names=${*:-wear contact batch jax fe sensitivity diagnose}
out=${OUT:-gpu-bench}
mkdir -p "$out"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/gpu.txt"
python -c "import warp as wp; wp.init(); print('warp', wp.__version__)" 2>&1 | tail -1 | tee -a "$out/gpu.txt"
bench() {  # name, limit [s], command...
    local name=$1 limit=$2; shift 2
    echo "=== $name ($*)"
    local t0=$SECONDS
    timeout "$limit" "$@" > "$out/$name.log" 2>&1
    local rc=$?
    grep -v -i "warning\|^Module\|^Warp " "$out/$name.log" | tail -25
    echo "--- $name rc=$rc in $((SECONDS - t0)) s"
}
for name in $names; do
    case $name in
        wear) bench wear 120 python studies/bench_wear.py --device "$dev" --numpy-increments 1 ;;
        contact) bench contact 90 python studies/bench_contact.py --device "$dev" --no-numpy ;;
        batch) bench batch 220 python studies/bench_batch.py --device "$dev" --runs 1000 ;;
        jax) bench jax 60 python studies/bench_jax.py --device "$dev" ;;
        fe) bench fe 200 python studies/bench_fe.py --device "$dev" --no-run ;;  # set-up and cycles
        fe-run) bench fe-run 590 python studies/bench_fe.py --device "$dev" ;;  # with the 5-Mc runs (~16 min on CPU)
        sensitivity) bench sensitivity 90 python studies/bench_sensitivity.py --device "$dev" ;;
        diagnose) bench diagnose 200 python studies/bench_diagnose.py --device "$dev" ;;
        *) echo "unknown benchmark $name" ;;
    esac
done
