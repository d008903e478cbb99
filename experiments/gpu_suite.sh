#!/usr/bin/env bash
# Every GPU figure of the report, part by part: each part under its own timeout, its JSON
# written as it goes; a part cut off by its timeout keeps what it wrote.
#
#   OUT=/tmp/gpu PARTS="generalize worlds-bench" bash experiments/gpu_suite.sh
#
# Parts and what they took on one H100 or H200 (timeouts leave ~30% margin):
#   reproduce-paper  paper preset, 5 seeds vmapped, up to 300 iterations (~1.05 s each) + evals
#   reproduce-fast   fast preset, 5 seeds + greedy / oracle baselines: 178 s (H100); merged
#                    (--merge) into the results/paper_<device>.json of the tree when there is one
#   trainers         ours-fast and brax to the paper's rule or 150 s each: ~250 s
#   simulators       ours vs crazyflow at 16,384 envs (1,024 took ~50 s with compiles); needs
#                    crazyflow installed (`pip install crazyflow`)
#   scale            bench_scale.py on 1 device (its env part compiled for 165 s on the H100)
#   determinism      two runs + a resume of 4 fast iterations: < 130 s
#   determinism-fresh  the same with run b in a fresh process; then autotuning off
#   generalize       experiments/generalize.py, paper-map and random-world policies x 3 seeds,
#                    trained at once, 1,000 held-out episodes per family: 254 s (H200)
#   worlds-bench     bench_env.py's worlds section at 65,536 envs and the obstacle sweep: 210 s
#   env-bench        bench_env.py's full step (rigid-body physics, the default) against
#                    physics="mjx", raw mjx.step and the memory-bandwidth bound, 65,536 and
#                    262,144 envs
#   cold-start       bench_cold_start.py: `python -m uav_rl.train --preset fast` cold and warm,
#                    and the evaluator on a shipped policy (3 seeds x 2 modes x 1,000 episodes)
#   paper-speed      bench_paper_iteration.py: the paper preset's s/iteration, 5 seeds, for the
#                    SGD loop variants
#   env-full         bench_env.py's full step at 65,536 envs: ~60 s
#   cold-start-pair  the train command cold and warm without the evaluator: ~100 s
#   general          generalize.py: the general policies (MLP + previous action, GRU), 3 seeds
#                    each, trained at once (270 s each), every family, ideal and realistic:
#                    train 362 s + ideal 198 s + realistic 55 s (H100)
#   robustness       robustness.py on the shipped policies, 12 processes: 238 s (H100)
#   cameras          bench_env.py's camera cases (9x12 to 64x64, full caster) at 65,536 envs
#   cameras-culled   the same with the culled caster
#   cameras-roofline the 32x32 and 64x64 camera cases with XLA's cost analysis (bytes, FLOPs,
#                    the fractions; the counted programs compiled without autotuning; the timed
#                    ones from cameras-cached's compile cache where it ran before)
#   cameras-cached   the 32x32 and 64x64 camera cases' programs compiled first, 4 processes at
#                    once, into a compile cache (`--compile-only`), then each case timed from it
#   cameras-kernel   the camera cases with the XLA caster and with the fused Pallas kernel
#                    (sensor_kernel="pallas"), paired, at 65,536 envs: compiled 4 at a time into a
#                    cache first, then each timed from it (KERNEL_CASES, a space-separated
#                    list of bench_env.py's case:size, overrides the cases)
#   observe-kernel   the observation alone (bench_env.py --sections observe) at 65,536 envs:
#                    full and culled, XLA and the fused kernel, paper 9x12 to forest 64x64
#   camera-speed     the camera preset's seconds per iteration with 1 and 3 seeds (6 iterations
#                    each): whether vmapping the conv learner over seeds is its cost
#   camera-train     generalize.py's camera policy (--preset camera, 3 seeds, <= 240 s of training),
#                    then held-out random, forest and city against pretrained:random
#
# Parts run in the order PARTS names them. Results land in $OUT/results/ with the layout of
# experiments/results/ (copy them over), the logs in $OUT/logs/, and everything once more in
# $OUT/results.tgz.
set -u
OUT=${OUT:?set OUT to a directory}
PARTS=${PARTS:?set PARTS to some of: reproduce-paper reproduce-fast trainers simulators scale determinism determinism-fresh generalize worlds-bench env-bench cold-start paper-speed env-full cold-start-pair general robustness cameras cameras-culled cameras-roofline cameras-cached cameras-kernel observe-kernel camera-speed camera-train}
R=$OUT/results
mkdir -p "$R/figures" "$OUT/logs"
export PYTHONUNBUFFERED=1
slug=$(python -c "from uav_rl import provenance; print(provenance.device_slug())" 2>/dev/null | tail -1)

declare -A LIMIT CMD
part() {  # part NAME TIMEOUT_S COMMAND...: registers a part; they run in the order of PARTS
  local name=$1
  LIMIT[$name]=$2
  shift 2
  CMD[$name]=$(printf '%q ' "$@")
}

run_part() {
  local name=$1 t0=$SECONDS
  if [ "$name" = reproduce-fast ] && [ -f "experiments/results/paper_$slug.json" ] &&
    [ ! -f "$R/paper_$slug.json" ]; then
    cp "experiments/results/paper_$slug.json" "$R/"  # the file --merge adds the fast rows to
  fi
  eval "timeout ${LIMIT[$name]} ${CMD[$name]}" >"$OUT/logs/$name.log" 2>&1
  echo "== $name: rc $? in $((SECONDS - t0)) s"
  grep -v "iter .*|\|warp" "$OUT/logs/$name.log" | tail -14
}

part reproduce-paper 560 python experiments/reproduce_paper.py --presets paper --no-baselines \
  --out-dir "$R"
part reproduce-fast 240 python experiments/reproduce_paper.py --presets fast --merge \
  --out-dir "$R"
part trainers 330 python experiments/compare_trainers.py --trainers ours-fast brax \
  --budget-s 150 --no-eval-sampled --out "$R/compare_trainers_$slug.json"
part simulators 200 python experiments/compare_simulators.py --num-envs 16384 --reps 3 \
  --out "$R/compare_simulators_${slug}_16k.json"
part scale 300 python experiments/bench_scale.py --devices 1 --max-seconds 60 \
  --out "$R/bench_scale_${slug}_x1.json"
# determinism's three runs compile one program: a cache (for this part only, so that no timed
# part above gets another's compile for free)
part determinism 150 env JAX_COMPILATION_CACHE_DIR=/tmp/uav_rl_jax_cache \
  python experiments/determinism.py --iterations 4 \
  --out "$R/determinism_$slug.json"
# the same command twice in two processes (each compiles, autotunes), then with autotuning off
part determinism-fresh 400 bash -c "python experiments/determinism.py --iterations 4 \
  --fresh-process --out $R/determinism_${slug}_fresh.json && \
  python experiments/determinism.py --iterations 4 --fresh-process --autotune-level 0 \
  --out $R/determinism_${slug}_fresh_autotune0.json"
part generalize 480 python experiments/generalize.py --parallel --policies paper-fast random \
  --runs-dir "$OUT/runs/generalize" --out "$R/generalize_$slug.json"
part worlds-bench 300 python experiments/bench_env.py --sections worlds --num-envs 65536 \
  --out "$R/bench_env_worlds_$slug.json"
part env-bench 420 python experiments/bench_env.py --sections full physics rigid \
  --num-envs 65536 262144 --out "$R/bench_env_$slug.json"
part cold-start 300 python experiments/bench_cold_start.py --out "$R/bench_cold_start_$slug.json"
part paper-speed 400 python experiments/bench_paper_iteration.py \
  --out "$R/bench_paper_iteration_$slug.json"
part env-full 90 python experiments/bench_env.py --sections full --num-envs 65536 \
  --out "$R/bench_env_full_$slug.json"
part cold-start-pair 130 python experiments/bench_cold_start.py --episodes 0 --runs 2 \
  --out "$R/bench_cold_start_${slug}_quick.json"
# the general policies trained at once for 270 s each (the shipped pretrained:general's run),
# then every family in 7 processes (the evaluation is compile- and planning-bound)
part general 590 bash -c "python experiments/generalize.py --phase train --parallel \
  --policies general general-gru --train-flags=--max-train-s=270 --runs-dir $OUT/runs/general && \
  python experiments/generalize.py --phase eval --jobs 7 --conditions ideal \
  --policies general general-gru pretrained:fast pretrained:random --runs-dir $OUT/runs/general \
  --out $R/generalize_general_$slug.json && \
  python experiments/generalize.py --phase eval --jobs 7 --conditions realistic \
  --policies general general-gru --runs-dir $OUT/runs/general \
  --out $R/generalize_general_realistic_$slug.json"
part robustness 590 python experiments/robustness.py --jobs 12 \
  --policies pretrained:fast pretrained:random pretrained:general --episodes 1000 \
  --out "$R/robustness_$slug.json"
# each camera case in a child process under its own timeout (a case that fails or hangs is a
# row with its error; the next starts on a clean device): timings first, then the culled
# caster, then the roofline (XLA's cost analysis: two more compiles a case)
part cameras 420 python experiments/bench_env.py --sections cameras --num-envs 65536 \
  --no-roofline --case-timeout 100 --cases paper:9x12 random:9x12 random:32x32 random:64x64 \
  forest:64x64 --out "$R/bench_env_cameras_$slug.json"
part cameras-culled 360 python experiments/bench_env.py --sections cameras --num-envs 65536 \
  --no-roofline --case-timeout 100 --cases random_culled:9x12 random_culled:32x32 \
  random_culled:64x64 forest_culled:64x64 --out "$R/bench_env_cameras_culled_$slug.json"
part cameras-roofline 590 env JAX_COMPILATION_CACHE_DIR=/tmp/uav_rl_camera_cache \
  python experiments/bench_env.py --sections cameras --num-envs 65536 --case-timeout 200 \
  --cases random:32x32 random_culled:32x32 random:64x64 random_culled:64x64 forest_culled:64x64 \
  --out "$R/bench_env_cameras_roofline_$slug.json"
CAMERA_CASES="random:32x32 random_culled:32x32 random_culled_bcast:32x32 random_culled_m3:32x32 \
random:64x64 random_culled:64x64 random_culled_m3:64x64 forest_culled:64x64"
cached_cases() {  # cached_cases PART CACHE COMPILE_S "CASES" RESULT: a part that compiles the
  # camera cases 4 processes at once into compile cache CACHE (for at most COMPILE_S), then
  # times each from it at 65,536 envs into $R/RESULT
  part "$1" 590 bash -c "export JAX_COMPILATION_CACHE_DIR=$2 XLA_PYTHON_CLIENT_PREALLOCATE=false; \
  printf '%s\n' $4 | timeout $3 xargs -P 4 -I{} python experiments/bench_env.py \
  --sections cameras --num-envs 65536 --no-roofline --compile-only --cases {} \
  --out $OUT/logs/compile_{}.json; \
  python experiments/bench_env.py --sections cameras --num-envs 65536 --no-roofline \
  --case-timeout 90 --cases $4 --out $R/$5"
}
cached_cases cameras-cached /tmp/uav_rl_camera_cache 200 "$CAMERA_CASES" \
  "bench_env_cameras_$slug.json"
KERNEL_CASES=${KERNEL_CASES:-"paper:9x12 paper_kernel:9x12 random:32x32 random_kernel:32x32 random_culled:32x32 \
random_culled_kernel:32x32 random:64x64 random_kernel:64x64 random_culled:64x64 \
random_culled_kernel:64x64 forest_culled:64x64 forest_culled_kernel:64x64 forest_kernel:64x64"}
cached_cases cameras-kernel /tmp/uav_rl_kernel_cache 240 "$KERNEL_CASES" \
  "bench_env_cameras_kernel_$slug.json"
part observe-kernel 300 python experiments/bench_env.py --sections observe --num-envs 65536 \
  --out "$R/bench_env_observe_$slug.json"
part camera-speed 300 bash -c "for k in 1 3; do python -m uav_rl.train --preset camera \
  --num-seeds \$k --max-iterations 6 --eval-episodes 0 --extra-eval-episodes 0 \
  --out $R/camera_speed_$slug/seeds_\$k || exit; \
  rm -rf $R/camera_speed_$slug/seeds_\$k/checkpoints; done"
# the camera preset's 3 seeds, training capped at 240 s (process start to trained within the
# 5 minutes asked), then held-out random, forest and city against the 9x12 random-world policy
part camera-train 590 bash -c "python experiments/generalize.py --phase train --policies camera \
  --train-flags=--max-train-s=240 --runs-dir $OUT/runs/camera && \
  python experiments/generalize.py --phase eval --jobs 3 --policies camera pretrained:random \
  --families random forest city --runs-dir $OUT/runs/camera --out $R/generalize_camera_$slug.json"
for name in $PARTS; do  # every name checked before the first part runs
  [ -n "${CMD[$name]+x}" ] || { echo "unknown part '$name'; parts: ${!CMD[*]}" >&2; exit 2; }
done
for name in $PARTS; do run_part "$name"; done
tar -czf "$OUT/results.tgz" -C "$OUT" results logs
