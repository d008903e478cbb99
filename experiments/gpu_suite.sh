#!/usr/bin/env bash
# Every GPU figure of the report in one device call (the device tool runs one command at a
# time, 10 minutes at most): each part under its own timeout, most important first, its JSON
# written as it goes; a part cut off by its timeout keeps what it wrote.
#
#   OUT=/tmp/gpu bash experiments/gpu_suite.sh            # on the GPU machine
#   (parts: reproduce trainers scale determinism simulators; PARTS="scale" picks some)
#
# All parts together need ~13 minutes, more than one call's 10: run it as two calls,
#   PARTS="reproduce trainers"  (~8 min)   and   PARTS="scale determinism simulators" (~5 min).
# The second needs the crazyflow wheels of .whl-peers/ carried and installed as well.
#
# Results land in $OUT/results/ with the layout of experiments/results/ (copy them over), the
# logs in $OUT/logs/, and everything once more in $OUT/results.tgz.
set -u
OUT=${OUT:?set OUT to a directory}
PARTS=${PARTS:-"reproduce trainers scale determinism simulators"}
R=$OUT/results
mkdir -p "$R/figures" "$OUT/logs"
export PYTHONUNBUFFERED=1
slug=$(python -c "from uav_rl import provenance; print(provenance.device_slug())" 2>/dev/null | tail -1)

part() {  # part NAME TIMEOUT_S COMMAND...
  local name=$1 limit=$2
  shift 2
  case " $PARTS " in *" $name "*) ;; *) return ;; esac
  local t0=$SECONDS
  timeout "$limit" "$@" >"$OUT/logs/$name.log" 2>&1
  echo "== $name: rc $? in $((SECONDS - t0)) s"
  grep -v "iter .*|\|warp" "$OUT/logs/$name.log" | tail -14
}

part reproduce 300 python experiments/reproduce_paper.py --out-dir "$R"
part trainers 170 python experiments/compare_trainers.py --trainers ours-fast brax \
  --budget-s 60 --no-eval-sampled --out "$R/compare_trainers_$slug.json"
part scale 150 python experiments/bench_scale.py --devices 1 --max-seconds 60 \
  --out "$R/bench_scale_${slug}_x1.json"
# determinism's three runs compile one program: a cache (for this part only, so that no timed
# part above gets another's compile for free)
part determinism 60 env JAX_COMPILATION_CACHE_DIR=/tmp/uav_rl_jax_cache \
  python experiments/determinism.py --iterations 4 \
  --out "$R/determinism_$slug.json"
part simulators 90 python experiments/compare_simulators.py --num-envs 1024 16384 --reps 3 \
  --out "$R/compare_simulators_$slug.json"
tar -czf "$OUT/results.tgz" -C "$OUT" results logs
