#!/usr/bin/env bash
# The GPU check of issue 19, run from a pack made by `cargo xtask device-pack` (this file is its
# device_check.sh) on a machine with torch 2.11.0 and no Rust toolchain:
#
#   env          uname, GPU, driver, python/torch/numpy/segment_anything, `ldd` of every binary
#   doctor       smf doctor
#   bench_fp32   smf-bench side by side with PyTorch: ViT-L encoder, CFNet, whole sam_vit_l at 384x1248
#   bench_tf32   the same with --tf32
#   bench_bf16   the ViT-L encoder and the whole sam_vit_l with --bf16 (CFNet has no encoder to cast)
#   inputs       (tiny size only) a 128x256 crop of Motorcycle for the infer steps
#   infer_fp32   smf infer on Motorcycle (sam_vit_l, seeded random weights or --checkpoint), EPE vs GT
#   infer_bf16   the same with --bf16 (the foundation model in bfloat16)
#   infer_amp_bf16  the same with --precision bf16 (the whole network under autocast)
#   infer_fp32_again   the fp32 run once more (same seed), for the noise floor of the comparison
#   disp_diff_bf16     |bf16 - fp32| over the whole map and the EPE difference on the GT pixels (CUDA only)
#   disp_diff_amp_bf16 the same for --precision bf16 (CUDA only)
#   disp_diff_fp32     the same between the two fp32 runs (exactly 0 on the CPU)
#   train_step   smf train: the dual-branch self-supervised step of sam_vit_l at 320x832, batch 1, timed
#   dist_1rank   smf-dist-selftest verify nccl cuda, one rank           (CPU: gloo cpu)
#   dist_2ranks  the same with 2 ranks on the one GPU (CPU: gloo cpu); NCCL may refuse two ranks
#                on one GPU, so on CUDA a failure here is reported as status=allowed-failure
#   dist_gloo_cuda_2ranks  Gloo on CUDA tensors, 2 ranks (CUDA only)
#
# Every step runs under `timeout`, inside an overall budget, and prints its own output and a
# `step <name> status=... rc=... secs=... peak_gpu_mib=...` line whatever the other steps do;
# the last line counts them. Peak GPU memory is sampled with nvidia-smi (device-wide and per
# process) every 0.2 s while a step runs; the caching allocators keep what they took, so the peak
# of a short step is not missed.
#
# On the CPU (`--device cpu`, the dry run) the sizes are tiny, the --tf32 / --bf16 steps must be
# rejected with a "CUDA only" error (status=expected-error), and NCCL is replaced by Gloo.
set -u -o pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
usage() {
  cat <<EOF
usage: bash device_check.sh [--device cuda|cpu] [--size full|tiny] [--python PY] [--torch-lib DIR]
                            [--out DIR] [--work DIR] [--budget SECONDS] [--steps a,b,...] [--checkpoint FILE]

  --device      cuda (default) or cpu (the dry run)
  --size        full (default on cuda: the issue's sizes) or tiny (default on cpu)
  --python      a python with torch (default: \$SMF_PYTHON, else /opt/torch/.venv/bin/python3, else python3)
  --torch-lib   libtorch's folder for LD_LIBRARY_PATH (default: torch/lib of that python's torch)
  --out         logs: device_check.log and summary.txt (default: \$OUT when set, else /tmp/smf-device-check)
  --work        large files: bench weights, predictions, checkpoints (default: /tmp/smf-device-check-work)
  --budget      seconds for the whole check; steps that would not fit are skipped (default 480 cuda, 300 cpu)
  --steps       run only these steps (names above; comma-separated)
  --checkpoint  weights for the infer steps (default: random weights, --random-weights --seed 0)
EOF
}

DEVICE=cuda SIZE="" PY="${SMF_PYTHON:-}" TORCH_LIB="" LOGDIR="${OUT:-}" WORK="" BUDGET="" ONLY="" CHECKPOINT=""
while [ $# -gt 0 ]; do
  case "$1" in
    --device) DEVICE=$2; shift 2 ;;
    --size) SIZE=$2; shift 2 ;;
    --python) PY=$2; shift 2 ;;
    --torch-lib) TORCH_LIB=$2; shift 2 ;;
    --out) LOGDIR=$2; shift 2 ;;
    --work) WORK=$2; shift 2 ;;
    --budget) BUDGET=$2; shift 2 ;;
    --steps) ONLY=$2; shift 2 ;;
    --checkpoint) CHECKPOINT=$2; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "device_check.sh: unknown argument $1" >&2; usage >&2; exit 2 ;;
  esac
done
case "$DEVICE" in cuda|cuda:*) CUDA=1 ;; cpu) CUDA=0 ;; *) echo "device_check.sh: --device must be cuda, cuda:N or cpu (got $DEVICE)" >&2; exit 2 ;; esac
[ -n "$SIZE" ] || { [ $CUDA = 1 ] && SIZE=full || SIZE=tiny; }
case "$SIZE" in full|tiny) ;; *) echo "device_check.sh: --size must be full or tiny (got $SIZE)" >&2; exit 2 ;; esac
[ -n "$BUDGET" ] || { [ $CUDA = 1 ] && BUDGET=480 || BUDGET=300; }
if [ -z "$PY" ]; then
  if [ -x /opt/torch/.venv/bin/python3 ]; then PY=/opt/torch/.venv/bin/python3; else PY=python3; fi
fi
LOGDIR=${LOGDIR:-/tmp/smf-device-check}
WORK=${WORK:-/tmp/smf-device-check-work}
# the steps run in the pack's folder: make the paths given relative to the caller's absolute
abspath() { case "$1" in /*|"") printf '%s' "$1" ;; *) printf '%s/%s' "$PWD" "$1" ;; esac; }
case "$PY" in */*) PY=$(abspath "$PY") ;; esac
LOGDIR=$(abspath "$LOGDIR") WORK=$(abspath "$WORK") TORCH_LIB=$(abspath "$TORCH_LIB") CHECKPOINT=$(abspath "$CHECKPOINT")
mkdir -p "$LOGDIR" "$WORK" || exit 2
LOG="$LOGDIR/device_check.log" SUMMARY="$LOGDIR/summary.txt"
: >"$LOG"; : >"$SUMMARY"
exec 3>&1 4>&2
exec > >(tee -a "$LOG") 2>&1
TEE_PID=$!

if [ -z "$TORCH_LIB" ]; then
  TORCH_LIB=$("$PY" -c 'import os, torch; print(os.path.join(os.path.dirname(torch.__file__), "lib"))' 2>/dev/null) \
    || { echo "device_check.sh: $PY cannot import torch; give --python or --torch-lib"; exit 2; }
fi
[ -f "$TORCH_LIB/libtorch_cpu.so" ] || { echo "device_check.sh: no libtorch_cpu.so in --torch-lib $TORCH_LIB"; exit 2; }
export LD_LIBRARY_PATH="$TORCH_LIB${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
export SMF_PYTHON="$PY" SMF_SCRIPTS_DIR="$HERE/scripts" PYTHONUNBUFFERED=1
export PYTHONPATH="$HERE/python${PYTHONPATH:+:$PYTHONPATH}"
BIN="$HERE/bin"
cd "$HERE" || exit 2

if [ "$SIZE" = full ]; then
  PRESET=sam_vit_l TRAIN_CONFIG=configs/device/train_step_sam_vit_l.toml
  BENCH_SIZES=(--only sam_vit_l_384x1248,cfnet_384x1248,smformer_sam_vit_l_384x1248 --n 5 --warmup 2)
  BENCH_BF16=(--only sam_vit_l_384x1248 --n 5 --warmup 2)
else
  PRESET=tiny TRAIN_CONFIG=configs/device/train_step_tiny.toml
  BENCH_SIZES=(--smoke --only sam_vit,cfnet,smformer --n 1 --warmup 0)
  BENCH_BF16=(--smoke --only sam_vit,smformer --n 1 --warmup 0)
fi
if [ $CUDA = 1 ]; then DIST_BACKEND=nccl; DIST_DEVICE=cuda; else DIST_BACKEND=gloo; DIST_DEVICE=cpu; fi
WEIGHTS=(--random-weights --seed 0)
[ -n "$CHECKPOINT" ] && WEIGHTS=(--checkpoint "$CHECKPOINT")
MOTO=data/motorcycle
[ "$SIZE" = tiny ] && MOTO="$WORK/motorcycle_128x256" # a crop (step inputs), so the CPU dry run stays short
INFER=("$BIN/smf" infer --config "$PRESET" --device "$DEVICE" "${WEIGHTS[@]}" --left "$MOTO/im0.png" --right "$MOTO/im1.png" --gt "$MOTO/disp0GT.pfm")
[ "$SIZE" = tiny ] && INFER+=(--max-disp 64)

START=$(date +%s)
DEADLINE=$((START + BUDGET))
NOK=0 NFAIL=0 NSKIP=0
echo "# device_check device=$DEVICE size=$SIZE budget=${BUDGET}s python=$PY torch_lib=$TORCH_LIB pack=$HERE"
echo "# $(head -2 "$HERE/MANIFEST.txt" 2>/dev/null | tail -1)"

wanted() { [ -z "$ONLY" ] || [[ ",$ONLY," == *",$1,"* ]]; }

SAMPLER_PID=""
sampler_start() { # $1: samples file; device-wide and per-process used memory every 0.2 s
  : >"$1"
  [ $CUDA = 1 ] && command -v nvidia-smi >/dev/null || return 0
  ( while :; do
      nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits 2>/dev/null | head -1 | sed 's/^/total,/'
      nvidia-smi --query-compute-apps=pid,process_name,used_memory --format=csv,noheader,nounits 2>/dev/null
      sleep 0.2
    done >>"$1" ) &
  SAMPLER_PID=$!
}
sampler_stop() {
  if [ -n "$SAMPLER_PID" ]; then kill "$SAMPLER_PID" 2>/dev/null; wait "$SAMPLER_PID" 2>/dev/null; SAMPLER_PID=""; fi
}

# step NAME CAP_SECONDS [--expect-error PATTERN | --may-fail] -- COMMAND...
step() {
  local name=$1 cap=$2 expect="" mayfail=0; shift 2
  if [ "$1" = --expect-error ]; then expect=$2; shift 2; fi
  if [ "$1" = --may-fail ]; then mayfail=1; shift; fi
  [ "$1" = -- ] && shift
  wanted "$name" || return 0
  local now left t
  now=$(date +%s); left=$((DEADLINE - now - 5))
  t=$cap; [ $left -lt $t ] && t=$left
  if [ $t -lt 10 ]; then
    echo "step $name status=skipped reason=budget_spent" | tee -a "$SUMMARY"; NSKIP=$((NSKIP + 1)); return 0
  fi
  echo "=== step $name (timeout ${t}s): $*"
  local out="$WORK/$name.out" samples="$WORK/$name.gpu"
  sampler_start "$samples"
  local t0 rc status secs peak
  t0=$(date +%s.%N)
  if declare -F "$1" >/dev/null; then # a function of this script: run it in a child bash (exported below)
    timeout --kill-after=10 "$t" bash -c '"$@"' "$name" "$@" 2>&1 | tee "$out"
  else
    timeout --kill-after=10 "$t" "$@" 2>&1 | tee "$out"
  fi
  rc=${PIPESTATUS[0]}
  secs=$(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')
  sampler_stop
  if [ -n "$expect" ]; then
    if [ "$rc" != 0 ] && grep -q -- "$expect" "$out"; then status=expected-error; else status=failed; fi
  elif [ "$rc" = 0 ]; then status=ok
  elif [ "$rc" = 124 ] || [ "$rc" = 137 ]; then status=timeout
  else status=failed; fi
  [ "$status" != ok ] && [ $mayfail = 1 ] && status=allowed-failure
  peak="peak_gpu_mib=na"
  [ -s "$samples" ] && peak=$("$PY" scripts/device_check.py gpu-peak "$samples" 2>/dev/null || echo "peak_gpu_mib=na")
  echo "step $name status=$status rc=$rc secs=$secs $peak" | tee -a "$SUMMARY"
  case "$status" in ok|expected-error|allowed-failure) NOK=$((NOK + 1)) ;; *) NFAIL=$((NFAIL + 1)) ;; esac
}

env_report() {
  uname -a
  command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv,noheader
  "$PY" scripts/device_check.py env
  local rc=0 b missing
  for b in "$BIN"/*; do
    echo "ldd $(basename "$b"):"
    ldd "$b" | grep -E 'torch|c10|cuda|nccl|stdc\+\+|not found' | sed 's/^/  /'
    missing=$(ldd "$b" 2>&1 | grep -E 'not found|version .* not found')
    [ -n "$missing" ] && { echo "  MISSING: $missing"; rc=1; }
  done
  return $rc
}

train_step() {
  "$BIN/smf" train --config "$TRAIN_CONFIG" --device "$DEVICE" --out-dir "$WORK/train" --quiet \
    && "$PY" scripts/device_check.py train-summary "$WORK/train/metrics.jsonl"
}
export -f env_report train_step
export BIN PY CUDA WORK TRAIN_CONFIG DEVICE

step env 30 -- env_report
step doctor 30 -- "$BIN/smf" doctor
step bench_fp32 150 -- "$BIN/smf-bench" --device "$DEVICE" "${BENCH_SIZES[@]}" --work-dir "$WORK/bench"
TF32_EXPECT=() BF16_EXPECT=()
[ $CUDA = 0 ] && TF32_EXPECT=(--expect-error "CUDA only") BF16_EXPECT=(--expect-error "CUDA only")
step bench_tf32 120 "${TF32_EXPECT[@]}" -- "$BIN/smf-bench" --device "$DEVICE" --tf32 "${BENCH_SIZES[@]}" --work-dir "$WORK/bench"
step bench_bf16 90 "${BF16_EXPECT[@]}" -- "$BIN/smf-bench" --device "$DEVICE" --bf16 "${BENCH_BF16[@]}" --work-dir "$WORK/bench"
[ "$SIZE" = tiny ] && step inputs 30 -- "$PY" scripts/device_check.py crop data/motorcycle "$MOTO" 128x256
rm -f "$WORK"/disp_*.pfm # never compare the maps of an earlier run
step infer_fp32 90 -- "${INFER[@]}" --out "$WORK/disp_fp32.pfm"
step infer_bf16 90 "${BF16_EXPECT[@]}" -- "${INFER[@]}" --bf16 --out "$WORK/disp_bf16.pfm"
# --precision bf16 runs on CUDA and on a CPU with native bf16; elsewhere it is refused naming the instructions
AMP_EXPECT=()
[ $CUDA = 0 ] && ! grep -qwE 'avx512_bf16|amx_bf16' /proc/cpuinfo && AMP_EXPECT=(--expect-error "native bfloat16")
step infer_amp_bf16 90 "${AMP_EXPECT[@]}" -- "${INFER[@]}" --precision bf16 --out "$WORK/disp_amp_bf16.pfm"
step infer_fp32_again 90 -- "${INFER[@]}" --out "$WORK/disp_fp32_again.pfm"
DIFF=("$PY" scripts/device_check.py disp-diff "$WORK/disp_fp32.pfm")
[ $CUDA = 1 ] && step disp_diff_bf16 30 -- "${DIFF[@]}" "$WORK/disp_bf16.pfm" --gt "$MOTO/disp0GT.pfm"
[ $CUDA = 1 ] && step disp_diff_amp_bf16 30 -- "${DIFF[@]}" "$WORK/disp_amp_bf16.pfm" --gt "$MOTO/disp0GT.pfm"
step disp_diff_fp32 30 -- "${DIFF[@]}" "$WORK/disp_fp32_again.pfm" --gt "$MOTO/disp0GT.pfm"
rm -rf "$WORK/train"
step train_step 150 -- train_step
step dist_1rank 40 -- "$BIN/smf-dist-selftest" verify $DIST_BACKEND $DIST_DEVICE
DIST2_MAY=()
[ $CUDA = 1 ] && DIST2_MAY=(--may-fail)
step dist_2ranks 40 "${DIST2_MAY[@]}" -- "$BIN/smf-dist-selftest" launch 2 verify $DIST_BACKEND $DIST_DEVICE
[ $CUDA = 1 ] && step dist_gloo_cuda_2ranks 40 -- "$BIN/smf-dist-selftest" launch 2 verify gloo cuda

echo "device_check done: ok=$NOK failed=$NFAIL skipped=$NSKIP secs=$(( $(date +%s) - START )) (summary: $SUMMARY)" | tee -a "$SUMMARY"
# let tee write the whole log before this script returns (the device tool collects it then)
exec 1>&3 2>&4 3>&- 4>&-
wait "$TEE_PID" 2>/dev/null
[ $NFAIL = 0 ]
