#!/usr/bin/env bash
# Runs a pack of tools/gpu_pack.sh on a machine with a Vulkan GPU and no network, building
# nothing: `huprior3r info`, the packed op-case test executables, `bench-ops --json`, `tune` and
# `bench-pair` (dust3r_512_dpt at 512x288, f32 and f16 weights, batch 1 and 4), each under a
# timeout and all within one time budget (default 470 s, so the whole run fits 8 minutes). A
# failing or timed-out step does not stop the others. Writes OUT/report.json and OUT/report.md
# (every step's command, exit status, time and output tail) and OUT/logs/<step>.log.
#
#   gpu_run.sh [OUT]          OUT defaults to $OUT, else ./gpu_run_out
#
# Run it from the pack folder (it finds bin/, tests/, lib/ next to itself) or as tools/gpu_run.sh
# of a checkout that holds target/gpu_pack. Knobs (environment):
#   HUPRIOR3R_ADAPTER       the adapter (index or name); default: the first non-CPU adapter `info` lists
#   GPU_RUN_ALLOW_CPU=1     run the device steps even when the only adapter is a CPU one (lavapipe)
#   GPU_RUN_BUDGET_S        total seconds for all steps (470)
#   GPU_RUN_SKIP            step names or prefixes to skip, e.g. "bench-pair test:huprior3r__ops"
#   GPU_RUN_TEST_FILTER     a filter passed to every test executable (default: all tests)
#   GPU_RUN_BENCH_OPS_FILTER / GPU_RUN_BENCH_OPS_ITERS   bench-ops --filter / --iters (none / 5)
#   GPU_RUN_PAIR_PRESET / GPU_RUN_PAIR_SIZE   bench-pair preset and WxH (dust3r_512_dpt / 512x288)
#   GPU_RUN_DTYPES / GPU_RUN_BATCHES          weight types and batch sizes ("f32 f16" / "1 4")
#   HUPRIOR3R_TUNING_CACHE  the kernel-tuning cache (default OUT/tuning_cache, shared by the steps)
#   GPU_RUN_BUNDLED_LOADER=1  use the pack's libvulkan.so.1 even where the system has one
set -uo pipefail

here=$(cd "$(dirname "$0")" && pwd)
pack=$here
if [ ! -x "$pack/bin/huprior3r" ] && [ -x "$here/../target/gpu_pack/bin/huprior3r" ]; then
    pack=$(cd "$here/../target/gpu_pack" && pwd)
fi
if [ ! -x "$pack/bin/huprior3r" ]; then
    echo "gpu_run: no pack next to this script (bin/huprior3r); build one with tools/gpu_pack.sh" >&2
    exit 2
fi
out=${1:-${OUT:-gpu_run_out}}
mkdir -p "$out/logs"
out=$(cd "$out" && pwd)
bin=$pack/bin/huprior3r
budget=${GPU_RUN_BUDGET_S:-470}
t_start=$(date +%s)
deadline=$((t_start + budget))
started=$(date -u +%Y-%m-%dT%H:%M:%SZ)

# The Vulkan loader: the system's where there is one, else the pack's.
if [ "${GPU_RUN_BUNDLED_LOADER:-0}" = 1 ] || ! ldconfig -p 2>/dev/null | grep -q 'libvulkan\.so\.1 '; then
    if [ -e "$pack/lib/libvulkan.so.1" ]; then
        export LD_LIBRARY_PATH="$pack/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
        loader="bundled ($pack/lib/libvulkan.so.1)"
    else
        loader="none found (no system loader, none in the pack)"
    fi
else
    loader="system ($(ldconfig -p | awk '/libvulkan\.so\.1 / {print $NF; exit}'))"
fi
# Tuning choices measured by one step are reused by the next, and land in the output.
export HUPRIOR3R_TUNING_CACHE=${HUPRIOR3R_TUNING_CACHE:-$out/tuning_cache}
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-$(mktemp -d)}

# Steps run in OUT: whatever a binary writes next to itself lands with the report.
cd "$out" || exit 2
steps=$out/steps.tsv
: >"$steps"
skipped() { # name: whether GPU_RUN_SKIP names it or a prefix of it
    local s
    for s in ${GPU_RUN_SKIP:-}; do
        case "$1" in "$s"*) return 0 ;; esac
    done
    return 1
}
record() { # name rc status seconds timeout cmd
    printf '%s\t%s\t%s\t%s\t%s\t%s\n' "$1" "$2" "$3" "$4" "$5" "$6" >>"$steps"
}
run_step() { # name timeout cmd...: runs under min(timeout, what is left of the budget)
    local name=$1 limit=$2
    shift 2
    local log=$out/logs/${name//[^A-Za-z0-9_.-]/_}.log
    local cmd="$*"
    if skipped "$name"; then
        echo "skipped (GPU_RUN_SKIP)" >"$log"
        record "$name" - skipped 0 "$limit" "$cmd"
        return
    fi
    if [ -n "${no_device:-}" ] && [ "$name" != info ]; then
        echo "skipped: $no_device" >"$log"
        record "$name" - skipped 0 "$limit" "$cmd"
        return
    fi
    local left=$((deadline - $(date +%s)))
    if [ "$left" -lt 10 ]; then
        echo "skipped: the ${budget} s budget is spent" >"$log"
        record "$name" - skipped 0 "$limit" "$cmd"
        return
    fi
    [ "$limit" -gt "$left" ] && limit=$left
    echo "gpu_run: $name (timeout ${limit} s): $cmd"
    local t0 t1 rc status
    t0=$(date +%s.%N)
    timeout -k 5 "$limit" "$@" >"$log" 2>&1
    rc=$?
    t1=$(date +%s.%N)
    case $rc in
        0) status=ok ;;
        124 | 137) status=timeout ;;
        *) status=failed ;;
    esac
    record "$name" "$rc" "$status" "$(awk -v a="$t0" -v b="$t1" 'BEGIN {printf "%.1f", b - a}')" "$limit" "$cmd"
    echo "gpu_run: $name: $status (rc $rc)"
}

# 1. info, and the adapter the device steps use.
run_step info 30 "$bin" info
adapter_line=""
if [ -z "${HUPRIOR3R_ADAPTER:-}" ]; then
    adapter_line=$(grep -E '^  \[[0-9]+\] ' "$out/logs/info.log" | grep -v '(Cpu,' | head -1 | sed 's/^ *//')
    if [ -n "$adapter_line" ]; then
        HUPRIOR3R_ADAPTER=$(sed -E 's/^\[([0-9]+)\].*/\1/' <<<"$adapter_line")
        export HUPRIOR3R_ADAPTER
    elif [ "${GPU_RUN_ALLOW_CPU:-0}" = 1 ]; then
        adapter_line=$(grep -E '^  \[[0-9]+\] ' "$out/logs/info.log" | head -1 | sed 's/^ *//')
    else
        no_device="no GPU adapter in \`huprior3r info\` (GPU_RUN_ALLOW_CPU=1 runs on the CPU adapter)"
    fi
else
    adapter_line="HUPRIOR3R_ADAPTER=$HUPRIOR3R_ADAPTER (given)"
fi

# 2. the op-case tests (every packed test executable).
for t in "$pack"/tests/*; do
    [ -x "$t" ] || continue
    # shellcheck disable=SC2086 # the filter is optional
    run_step "test:$(basename "$t")" 150 "$t" ${GPU_RUN_TEST_FILTER:-}
done

# 3. bench-ops (roofline first), JSON for tracking.
ops_args=(--iters "${GPU_RUN_BENCH_OPS_ITERS:-5}" --json "$out/bench_ops.json")
[ -n "${GPU_RUN_BENCH_OPS_FILTER:-}" ] && ops_args+=(--filter "$GPU_RUN_BENCH_OPS_FILTER")
run_step bench-ops 100 "$bin" bench-ops "${ops_args[@]}"

# 4. bench-pair. First `tune` per weight type (the kernel variants measured on this device, for
# the largest batch too, into the shared cache), so the benchmarks time the forward and not the
# tuning; where tuning did not finish, that type's benchmarks run --no-autotune (default
# variants). Then batch 1 for every weight type (the headline numbers), then the batches.
preset=${GPU_RUN_PAIR_PRESET:-dust3r_512_dpt}
size=${GPU_RUN_PAIR_SIZE:-512x288}
batches=${GPU_RUN_BATCHES:-1 4}
max_batch=$(tr ' ' '\n' <<<"$batches" | sort -n | tail -1)
declare -A no_tune
for d in ${GPU_RUN_DTYPES:-f32 f16}; do
    run_step "tune-$d" 60 "$bin" tune --preset "$preset" --size "$size" --dtype "$d" --batch "${max_batch:-1}"
    [ "$(tail -1 "$steps" | cut -f3)" = ok ] || no_tune[$d]=1
done
for b in $batches; do
    for d in ${GPU_RUN_DTYPES:-f32 f16}; do
        extra=()
        [ "$b" = 1 ] && extra+=(--roofline)
        [ -n "${no_tune[$d]:-}" ] && extra+=(--no-autotune)
        run_step "bench-pair-$d-b$b" "$([ "$b" = 1 ] && echo 75 || echo 100)" \
            "$bin" bench-pair --preset "$preset" --size "$size" --dtype "$d" --batch "$b" --iters 1 --top 12 ${extra[@]+"${extra[@]}"}
    done
done

# ---- the report ------------------------------------------------------------------------------
finished=$(date -u +%Y-%m-%dT%H:%M:%SZ)
wall=$(($(date +%s) - t_start))
json_str() { # stdin → a JSON string literal (control characters other than \n and \t dropped)
    local s
    s=$(tr -d '\000-\010\013-\037\177')
    s=${s//\\/\\\\}
    s=${s//\"/\\\"}
    s=${s//$'\t'/\\t}
    s=${s//$'\n'/\\n}
    printf '"%s"' "$s"
}
cpu=$(awk -F': ' '/^model name/ {print $2; exit}' /proc/cpuinfo 2>/dev/null)
gpu=$(command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null)
tail_of() { tail -n 50 "$1" 2>/dev/null; }
{
    echo "{"
    echo "  \"schema\": \"huprior3r-gpu-run/1\","
    echo "  \"started\": \"$started\", \"finished\": \"$finished\", \"wall_s\": $wall, \"budget_s\": $budget,"
    echo "  \"host\": {\"uname\": $(uname -srm | json_str), \"cpu\": $(json_str <<<"$cpu"), \"cores\": $(nproc), \"nvidia_smi\": $(json_str <<<"$gpu")},"
    echo "  \"loader\": $(json_str <<<"$loader"),"
    echo "  \"adapter\": $(json_str <<<"$adapter_line"),"
    echo "  \"pack_manifest\": $(json_str <"$pack/MANIFEST" 2>/dev/null || echo '""'),"
    echo "  \"steps\": ["
    first=1
    while IFS=$'\t' read -r name rc status secs limit cmd; do
        [ "$first" = 1 ] || echo ","
        first=0
        log=$out/logs/${name//[^A-Za-z0-9_.-]/_}.log
        printf '    {"name": %s, "command": %s, "timeout_s": %s, "rc": %s, "status": "%s", "seconds": %s, "log": %s, "tail": %s}' \
            "$(json_str <<<"$name")" "$(json_str <<<"$cmd")" "$limit" "$([ "$rc" = - ] && echo null || echo "$rc")" \
            "$status" "$secs" "$(json_str <<<"logs/$(basename "$log")")" "$(tail_of "$log" | json_str)"
    done <"$steps"
    echo ""
    echo "  ],"
    if [ -s "$out/bench_ops.json" ]; then
        echo "  \"bench_ops\": $(cat "$out/bench_ops.json")"
    else
        echo "  \"bench_ops\": null"
    fi
    echo "}"
} >"$out/report.json"

{
    echo "# huprior3r GPU run"
    echo
    echo "- started $started, finished $finished: ${wall} s of a ${budget} s budget"
    echo "- host: $(uname -srm); CPU: ${cpu:-unknown} ($(nproc) cores)${gpu:+; nvidia-smi: $gpu}"
    echo "- Vulkan loader: $loader"
    echo "- adapter: ${adapter_line:-none}${no_device:+ — $no_device}"
    echo "- pack: $(tr '\n' ';' <"$pack/MANIFEST" 2>/dev/null | sed 's/;/; /g')"
    echo
    echo "| step | status | exit | seconds | timeout |"
    echo "|---|---|---|---|---|"
    while IFS=$'\t' read -r name rc status secs limit cmd; do
        echo "| \`$name\` | $status | $rc | $secs | $limit |"
    done <"$steps"
    echo
    if grep -qs '^roofline on' "$out/logs/bench-ops.log"; then
        echo "## Roofline (bench-ops)"
        echo
        echo '```'
        sed -n '/^cpu:/,/stream_texture/p' "$out/logs/bench-ops.log"
        echo '```'
        echo
    fi
    summary=$(grep -hE '^(model |steady state:|batched:|device memory:|host: )' "$out"/logs/bench-pair-*.log 2>/dev/null)
    if [ -n "$summary" ]; then
        echo "## bench-pair summary"
        echo
        for f in "$out"/logs/bench-pair-*.log; do
            grep -qE '^steady state:' "$f" || continue
            echo "**$(basename "$f" .log)**"
            echo '```'
            grep -E '^(model |steady state:|batched:|device memory:|host: )' "$f"
            echo '```'
        done
        echo
    fi
    echo "## Steps"
    while IFS=$'\t' read -r name rc status secs limit cmd; do
        echo
        echo "### \`$name\`: $status (exit $rc, $secs s)"
        echo
        echo "\`$cmd\`"
        echo
        echo '```'
        tail_of "$out/logs/${name//[^A-Za-z0-9_.-]/_}.log"
        echo '```'
    done <"$steps"
} >"$out/report.md"

echo "gpu_run: report in $out/report.md and $out/report.json (${wall} s)"
awk -F'\t' '{printf "  %-28s %-8s rc %-4s %6s s\n", $1, $3, $2, $4}' "$steps"
# The exit status says whether every step that ran passed (the report is written either way).
! cut -f3 "$steps" | grep -qE '^(failed|timeout)$'
