#!/usr/bin/env bash
# One video of a dataset per Slurm array task, with the CLI alone: the plain alternative to
# huprior3r.dataset's Ray runner for clusters without Ray (docs/datasets.md §6).
#
#   python -m huprior3r.dataset list DATASET > videos.tsv          # once, where the package is
#   VIDEOS=videos.tsv OUT=out MODEL=model_dir \
#     sbatch --array=0-$(( $(wc -l < videos.tsv) - 1 ))%16 tools/slurm/reconstruct_array.sh [FLAGS…]
#   python -m huprior3r.dataset collect DATASET -o out              # out/report.json
#
# Task K reconstructs line K+1 of $VIDEOS (name, frames, mono, smpl, focals; tab-separated, empty
# fields allowed) into $OUT/<name>, its stderr in $OUT/logs/<name>.err; FLAGS go to
# `huprior3r reconstruct` as they are (e.g. --graph swin-3 --dtype f16). A requeued or re-run task
# resumes from $OUT/<name>/cache and takes over a killed run's lock, as the CLI always does.
# $HUPRIOR3R_BIN names the binary (default: huprior3r on PATH).
#SBATCH --job-name=huprior3r-dataset
#SBATCH --gres=gpu:1
#SBATCH --cpus-per-task=4
#SBATCH --requeue
set -euo pipefail
: "${VIDEOS:?VIDEOS must name the video list (python -m huprior3r.dataset list DATASET > videos.tsv)}"
: "${OUT:?OUT must name the output folder}"
: "${MODEL:?MODEL must name the model folder or .safetensors file}"
task="${SLURM_ARRAY_TASK_ID:?SLURM_ARRAY_TASK_ID is unset: submit with sbatch --array=0-N}"
case "$task" in
    ''|*[!0-9]*) echo "SLURM_ARRAY_TASK_ID=$task: expected a number" >&2; exit 2 ;;
esac
line="$(sed -n "$((task + 1))p" "$VIDEOS")"
if [ -z "$line" ]; then
    echo "$VIDEOS: no line $((task + 1)) for array task $task ($(wc -l < "$VIDEOS") videos)" >&2
    exit 2
fi
# cut keeps empty fields (read with IFS=tab would merge them)
field() { cut -f"$1" <<<"$line"; }
name="$(field 1)" frames="$(field 2)" mono="$(field 3)" smpl="$(field 4)" focals="$(field 5)"
args=(reconstruct --model "$MODEL" --frames "$frames" -o "$OUT/$name" --quiet)
[ -z "$mono" ] || args+=(--mono-depth "$mono")
[ -z "$smpl" ] || args+=(--smpl-depth "$smpl")
[ -z "$focals" ] || args+=(--focals "$focals")
mkdir -p "$OUT/logs"
exec "${HUPRIOR3R_BIN:-huprior3r}" "${args[@]}" "$@" 2> "$OUT/logs/$name.err"
