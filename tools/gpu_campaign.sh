#!/usr/bin/env bash
# The GPU measurements of docs/benchmarks.md, in parts that each end within 10 minutes.
#
# Usage: bash tools/gpu_campaign.sh OUT_DIR PART [WHEEL_DIR]
#   OUT_DIR    folder for the results and campaign.log (created)
#   PART       setup | diag | env | robust | parts | rest | train | rleval | contours
#              | all (= env robust parts rest)
#   WHEEL_DIR  optional folder of wheels to install first (pip --target, for a machine whose
#              Python lacks mujoco, mujoco-mjx, brax, ...); installed into $TMPDIR/site
#
# Run from the repository root. Environment variables set the parts' options:
#   env:    the controlled vs bare step benchmark (experiments.bench_env); ENV_SIZES (batch
#           sizes, default 1024,4096,8192), ENV_NEWTON (WBC Newton solves, default
#           structured_stacked), ENV_START (WBC starting points, default lsq,bounds), ENV_CLEAR (WBC
#           leg clearances, e.g. off,0.02; default off), ENV_TAG (suffix of the
#           output name), ENV_TIMEOUT (s, default 540);
#   diag:   the WBC QP's status per Newton solve and matmul precision on 8 walking states
#           (tools.wbc_status); DIAG_TIMEOUT (default 150);
#   robust: 1000 robots walking 20 s (experiments.robustness); ROBUST_NEWTON (default
#           structured_stacked), ROBUST_TIMEOUT (default 540);
#   parts:  where the controlled step's time goes (experiments.bench_ctl_parts, B = 1024);
#           PARTS_VARIANTS (names of its VARIANTS), PARTS_SETTLE, PARTS_TIMEOUT (default 300);
#   train:  PPO with the gpu preset in TRAIN_RUN (default /tmp/ppo-gpu, which lives as long as
#           the machine stays warm: a second call resumes it and loads its cached state bank),
#           stopped by SIGTERM after TRAIN_S seconds (default 470; it checkpoints after the
#           iteration in progress); TRAIN_RESUME=DIR first copies a run folder brought along
#           (e.g. a committed compact checkpoint) into TRAIN_RUN when that holds none; compiled
#           code is cached in JAX_COMPILATION_CACHE_DIR (default /tmp/jax_cache); TRAIN_SET
#           (e.g. "ppo.learning_rate=1e-4 env.push_force_max_N=300") sets options of a fresh
#           run (train --set, one per word). The compact
#           checkpoint, progress and curve go to OUT_DIR/ppo-gpu, the policy to OUT_DIR/policy;
#   rleval: RL against the baseline with the policy of TRAIN_RUN (exported to OUT_DIR/policy),
#           or the policy folder EVAL_POLICY (copied there; e.g. a committed one):
#           EVAL_EPISODES (default 1000) 20 s episodes of the training distribution from the
#           run's state bank where TRAIN_RUN holds one, else from a bank recorded by the
#           command (experiments.train_episodes, the methods EVAL_METHODS, default
#           baseline,rl; EVAL_RANGE=START:STOP, only that part of the episodes, --episode-range;
#           EVAL_PUSH_FORCE=MIN_N,MAX_N, e.g. 200,400, the push range instead of
#           the policy's), then EVAL_TRIALS (default 500) trials of the paper's protocol per
#           method (experiments.make_trials, kangaroo_mjx.evaluate); EVAL_WHAT = episodes,
#           trials or both (default); EVAL_TIMEOUT (s per command, default 240). On an H100,
#           1000 baseline episodes ran at about 15 s per simulated second after a 57 s
#           compile, so 1000 episodes of one method need up to about 360 s: one method per
#           command (EVAL_WHAT=episodes EVAL_METHODS=baseline EVAL_TIMEOUT=540, then rl);
#   contours: make eval-contours with the gpu preset (1000 trials per quarter and method, one
#           batch of 4000 per method) and the default policy, into OUT_DIR/contours;
#           CONTOURS_POLICY (a policy folder instead of the committed default), CONTOURS_METHODS
#           (default baseline,rl; e.g. rl alone where the baseline's records exist),
#           CONTOURS_CHECK (trials per method of the plain-MuJoCo check, default 0: run it
#           where the records are brought back, e.g. `--preset gpu --engine-check 200` on a
#           CPU, which reuses them), CONTOURS_TIMEOUT (default 560);
#   rest:   the QP and planner tests on this machine's jax, the push table, the QP benchmark
#           and the cross-over runs.
set -u
if [ $# -lt 2 ]; then
  echo "usage: bash tools/gpu_campaign.sh OUT_DIR PART [WHEEL_DIR]" >&2
  exit 2
fi
OUT=$1
PART=$2
WHEELS=${3:-}
case "$PART" in setup|diag|env|robust|parts|rest|train|rleval|contours|all) ;; *)
  echo "PART must be one of setup diag env robust parts rest train rleval contours all," \
    "got '$PART'" >&2
  exit 2;;
esac
mkdir -p "$OUT"
export PYTHONPATH=$PWD
if [ -n "$WHEELS" ]; then
  SITE=${TMPDIR:-/tmp}/site
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target "$SITE" "$WHEELS"/*.whl || exit 1
  export PYTHONPATH=$SITE:$PWD
fi
export PYTHONUNBUFFERED=1
LOG=$OUT/campaign.log
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2>&1 | tee -a "$LOG"
python3 -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices())" 2>&1 | tee -a "$LOG"
# the commit: KANGAROO_COMMIT where the machine's copy of the tree has no usable git history
echo "commit ${KANGAROO_COMMIT:-$(git rev-parse --short HEAD 2>/dev/null)}" | tee -a "$LOG"
run() {  # run TIMEOUT_S ARGS...: one measurement, its output appended to the log
  local t=$1; shift
  timeout "$t" python3 "$@" 2>&1 | grep -v "import warp\|import mujoco_warp" | tee -a "$LOG"
}
if [ "$PART" = diag ]; then
  run "${DIAG_TIMEOUT:-150}" -m tools.wbc_status --modes structured,dense
fi
if [ "$PART" = all ] || [ "$PART" = env ]; then
  run "${ENV_TIMEOUT:-540}" -m experiments.bench_env --qp-loops while \
    --sizes "${ENV_SIZES:-1024,4096,8192}" --wbc-newton "${ENV_NEWTON:-structured_stacked}" \
    --wbc-start "${ENV_START:-lsq,bounds}" --leg-clearance "${ENV_CLEAR:-off}" \
    --out "$OUT/bench_env_gpu${ENV_TAG:-}.json"
fi
if [ "$PART" = all ] || [ "$PART" = robust ]; then
  run "${ROBUST_TIMEOUT:-540}" -m experiments.robustness --n-envs 1000 --seconds 20 \
    --chunk-s 2 --wbc-newton "${ROBUST_NEWTON:-structured_stacked}" --out "$OUT/robustness_gpu.json"
fi
if [ "$PART" = all ] || [ "$PART" = parts ]; then
  run "${PARTS_TIMEOUT:-300}" -m experiments.bench_ctl_parts --settle "${PARTS_SETTLE:-0}" \
    --wbc-variants "${PARTS_VARIANTS:-structured_stacked,structured,structured_map,dense}" \
    --out "$OUT/bench_ctl_parts_gpu.json"
fi
if [ "$PART" = train ]; then
  RUN_DIR=${TRAIN_RUN:-/tmp/ppo-gpu}
  export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache}
  if [ -n "${TRAIN_RESUME:-}" ] && [ ! -f "$RUN_DIR/checkpoint.msgpack" ]; then
    mkdir -p "$RUN_DIR" && cp -r "$TRAIN_RESUME"/. "$RUN_DIR"/
  fi
  if [ -f "$RUN_DIR/checkpoint.msgpack" ]; then
    targs=(--resume "$RUN_DIR")
  else
    targs=(--preset gpu --out "$RUN_DIR")
    for kv in ${TRAIN_SET:-}; do targs+=(--set "$kv"); done
  fi
  timeout -s TERM "${TRAIN_S:-470}" python3 -m kangaroo_mjx.training.train "${targs[@]}" 2>&1 \
    | grep -v "import warp\|import mujoco_warp" | tee -a "$LOG"
  mkdir -p "$OUT/ppo-gpu"
  for f in checkpoint.msgpack checkpoint.json config.json progress.csv training_curve.png; do
    [ -f "$RUN_DIR/$f" ] && cp "$RUN_DIR/$f" "$OUT/ppo-gpu/"
  done
  python3 -m kangaroo_mjx.training.export "$RUN_DIR" --out "$OUT/policy" 2>&1 \
    | grep -v "import warp\|import mujoco_warp" | tee -a "$LOG"
fi
if [ "$PART" = rleval ]; then
  RUN_DIR=${TRAIN_RUN:-/tmp/ppo-gpu}
  export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache}
  ET=${EVAL_TIMEOUT:-240}
  if [ -n "${EVAL_POLICY:-}" ]; then  # a policy folder brought along, e.g. a committed one
    mkdir -p "$OUT/policy" && cp -r "$EVAL_POLICY"/. "$OUT/policy"/
  else
    run 120 -m kangaroo_mjx.training.export "$RUN_DIR" --out "$OUT/policy"
  fi
  bank=(); [ -f "$RUN_DIR/bank.npz" ] && bank=(--bank "$RUN_DIR/bank.npz")
  WHAT=${EVAL_WHAT:-both}
  if [ "$WHAT" != trials ]; then
    run "$ET" -m experiments.train_episodes --policy "$OUT/policy" "${bank[@]}" \
      --episodes "${EVAL_EPISODES:-1000}" --methods "${EVAL_METHODS:-baseline,rl}" \
      ${EVAL_RANGE:+--episode-range "$EVAL_RANGE"} \
      ${EVAL_PUSH_FORCE:+--push-force "$EVAL_PUSH_FORCE"} --out "$OUT/train_episodes.json"
  fi
  [ "$WHAT" != episodes ] && run 60 -m experiments.make_trials --n "${EVAL_TRIALS:-500}" \
    --out "$OUT/trials.csv"
  [ "$WHAT" = episodes ] || for mode in baseline rl; do
    parg=(); [ "$mode" = rl ] && parg=(--policy "$OUT/policy")
    timeout "$ET" python3 -m kangaroo_mjx.evaluate --mode "$mode" "${parg[@]}" \
      --trials "$OUT/trials.csv" --batch "${EVAL_TRIALS:-500}" --json \
      >"$OUT/evaluate_$mode.json" 2>>"$LOG"
    python3 -c "import json,sys; print('$mode', json.load(open(sys.argv[1]))['summary'])" \
      "$OUT/evaluate_$mode.json" 2>&1 | tee -a "$LOG"
  done
fi
if [ "$PART" = contours ]; then
  export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache}
  cargs=(--methods "${CONTOURS_METHODS:-baseline,rl}")
  if [ -n "${CONTOURS_POLICY:-}" ]; then cargs+=(--policy "$CONTOURS_POLICY"); fi
  run "${CONTOURS_TIMEOUT:-560}" -m experiments.eval_contours --preset gpu \
    --engine-check "${CONTOURS_CHECK:-0}" "${cargs[@]}" --out "$OUT/contours"
fi
if [ "$PART" = all ] || [ "$PART" = rest ]; then
  run 100 -m pytest -q -x -p no:cacheprovider tests/test_qp_jax.py tests/test_planner_jax.py
  run 220 -m experiments.push_table --out "$OUT/push_table"
  run 120 -m experiments.bench --out "$OUT/bench_gpu.json"
  run 120 -m experiments.crossover --out "$OUT/crossover"
fi
