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
#   kernels          count_kernels.py: kernels per loop body of the CLI's step, paper (5 seeds)
#                    and fast (1 seed): ~60 s
#   substeps         bench_substeps.py: compile and run time for substep_unroll 1, 2, 5
#   cold-start-flags bench_cold_start.py without the evaluator, Triton GEMMs off (cuBLAS)
#   compile          bench_compile.py: the fast step's compile as one program, default flags /
#                    16 codegen threads / cuBLAS / ptxas -O0 (~35 s each)
#   compile-parallel bench_compile.py: its two halves compiled in parallel (what the CLI does)
#   compile-halves   bench_compile.py: each half's compile alone
#   compile-init     bench_compile.py: the initial state's program, the rollout and the learner,
#                    each compiled alone in a fresh process: ~60 s
#   cold-start-one-program  bench_cold_start.py's cold run with the step as one program
#   env-full         bench_env.py's full step at 65,536 envs: ~60 s
#   profile-compile  profile_compile.py: the host trace of the step's compile, summed by XLA
#                    scope, default flags and 16 codegen threads
#   cold-start-par16 bench_cold_start.py without the evaluator, 16 codegen threads
#   cold-start-quick the train command cold and warm without the evaluator, then cold with the
#                    step as one program: the two-against-one comparison in ~150 s
#   cold-start-unroll2  bench_cold_start.py's cold run with the fast preset's substep loop
#                    unrolled twice (--substep-unroll 2, the paper preset's) instead of once
#   cold-start-pair  the train command cold and warm without the evaluator: ~100 s
#   startup          profile_startup.py: the train command's start-up phases timed, one
#                    iteration without the evaluator: ~40 s
#   checkpoint       bench_checkpoint.py: one save of the fast preset's state, packed against
#                    flat: ~30 s
#
# Parts run in the order PARTS names them. Results land in $OUT/results/ with the layout of
# experiments/results/ (copy them over), the logs in $OUT/logs/, and everything once more in
# $OUT/results.tgz.
set -u
OUT=${OUT:?set OUT to a directory}
PARTS=${PARTS:?set PARTS to some of: reproduce-paper reproduce-fast trainers simulators scale determinism determinism-fresh generalize worlds-bench env-bench cold-start paper-speed kernels substeps cold-start-flags compile compile-parallel compile-halves compile-init profile-compile cold-start-one-program env-full cold-start-par16 cold-start-quick cold-start-unroll2 cold-start-pair startup checkpoint}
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
part kernels 150 bash -c "python experiments/count_kernels.py --preset paper --num-seeds 5 \
  --out $R/count_kernels_paper_$slug.json && python experiments/count_kernels.py --preset fast \
  --num-seeds 1 --out $R/count_kernels_fast_$slug.json"
part substeps 300 python experiments/bench_substeps.py --unroll 1 2 5 \
  --out "$R/bench_substeps_$slug.json"
part compile 330 python experiments/bench_compile.py --variants default par16 cublas ptxas_O0 \
  --modes whole --out "$R/bench_compile_fast_$slug.json"
part compile-parallel 120 python experiments/bench_compile.py --variants default par16 \
  --modes parallel --out "$R/bench_compile_fast_parallel_$slug.json"
part compile-halves 120 python experiments/bench_compile.py --variants default \
  --modes rollout learn --out "$R/bench_compile_fast_halves_$slug.json"
part compile-init 120 python experiments/bench_compile.py --variants default \
  --modes init rollout learn --out "$R/bench_compile_fast_programs_$slug.json"
part profile-compile 150 bash -c "python experiments/profile_compile.py \
  --out $R/profile_compile_fast_$slug.json && \
  XLA_FLAGS=--xla_gpu_force_compilation_parallelism=16 python experiments/profile_compile.py \
  --out $R/profile_compile_fast_${slug}_par16.json"
part cold-start-one-program 100 env UAV_RL_STEP_PROGRAMS=1 python experiments/bench_cold_start.py \
  --episodes 0 --runs 1 --out "$R/bench_cold_start_${slug}_one_program.json"
part env-full 90 python experiments/bench_env.py --sections full --num-envs 65536 \
  --out "$R/bench_env_full_$slug.json"
part cold-start-par16 150 python experiments/bench_cold_start.py --episodes 0 \
  --xla-flags=--xla_gpu_force_compilation_parallelism=16 \
  --out "$R/bench_cold_start_${slug}_par16.json"
part cold-start-quick 200 bash -c "python experiments/bench_cold_start.py --episodes 0 --runs 2 \
  --out $R/bench_cold_start_${slug}_quick.json && UAV_RL_STEP_PROGRAMS=1 \
  python experiments/bench_cold_start.py --episodes 0 --runs 1 \
  --out $R/bench_cold_start_${slug}_quick_one_program.json"
part cold-start-unroll2 100 python experiments/bench_cold_start.py --episodes 0 --runs 1 \
  --out "$R/bench_cold_start_${slug}_unroll2.json" --train-args --preset fast --substep-unroll 2
part cold-start-flags 150 python experiments/bench_cold_start.py --episodes 0 \
  --xla-flags=--xla_gpu_enable_triton_gemm=false --out "$R/bench_cold_start_${slug}_cublas.json"
part cold-start-pair 130 python experiments/bench_cold_start.py --episodes 0 --runs 2 \
  --out "$R/bench_cold_start_${slug}_quick.json"
part startup 90 python experiments/profile_startup.py --out "$R/profile_startup_$slug.json"
part checkpoint 60 python experiments/bench_checkpoint.py \
  --out "$R/bench_checkpoint_fast_$slug.json"
for name in $PARTS; do  # every name checked before the first part runs
  [ -n "${CMD[$name]+x}" ] || { echo "unknown part '$name'; parts: ${!CMD[*]}" >&2; exit 2; }
done
for name in $PARTS; do run_part "$name"; done
tar -czf "$OUT/results.tgz" -C "$OUT" results logs
