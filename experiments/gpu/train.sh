#!/bin/bash
# One lent-GPU call for issue 6, in three phases:
#   1. (LEARNING_ARGS set) experiments/bench/bench_learning.py alone on the card, so its timings are clean;
#   2. a joint training run (`xhand train $TRAIN_ARGS --minutes $MINUTES`) while the scripted
#      experts of EXPERT_HANDS are scored on the test objects beside it (`xhand evaluate --expert`,
#      at N = $POINTS: pass the run's --points; mostly CPU compile, and their IK-adapter env
#      programs land in the JAX cache for phase 3);
#   3. the trained policy scored on the test objects for EVAL_HANDS, one process per hand (a hand
#      the run did not train, e.g. rutgers, zero-shot with its IK adapter); beside them, with
#      TRANSFER_HAND, `xhand transfer $TRANSFER_ARGS` to that hand and its learned adapter's table.
# Every table goes through `xhand evaluate`: the same envs, physics and 8 x 3 grid.
#   LEARNING_ARGS="--batches 256,1024 --buffer 0 --train-hands=" TRAIN_ARGS="--hands shadow,allegro ..." \
#     MINUTES=3 POINTS=1024 EXPERT_HANDS="shadow allegro" EVAL_HANDS="shadow allegro" bash experiments/gpu/train.sh
# Keep LEARNING_S + MINUTES x 60 + 90 (env build and the final save) + EVAL_S (with TRANSFER_HAND:
# TRANSFER_S + EVAL_S) under the call's limit
# with a minute to spare. The training state (with its replay) stays on the host. Back under
# $OUT, packed after every phase: results.tgz (tables, the run's log.jsonl, policy.*, curve.png,
# the phase logs) and jaxcache.tgz (when under 16 MiB).
# A run over several calls: put --portable in TRAIN_ARGS; its folder (run.json, log.jsonl, policy.*, the newest
# portable checkpoint: about 9 MB at the default network) comes back as run.tgz; carry it as
# gpu_carry/run.tgz on the next call and the run continues there (a refill warm-up first).
# Only for the team's lent-GPU calls: carry .whl (slimmed by slim_wheels.py, 14 MB) and gpu_carry/cache
# (17 MB), plus gpu_carry/run.tgz (about 9 MB) and gpu_carry/jaxcache.tgz (under 16 MB) when an earlier
# call returned them: all four fit a call's 64 MiB. The cache only helps on the same kind of card.
set -o pipefail
source experiments/gpu/setup.sh
export PYTHONUNBUFFERED=1
WORK=$(mktemp -d)  # fresh per call, also on a warm machine
RUN=$WORK/run
RES=$WORK/results
mkdir -p $RES
[ -f gpu_carry/run.tgz ] && tar xzf gpu_carry/run.tgz -C $WORK && echo "continuing $(tail -1 $RUN/log.jsonl | cut -c1-60)"
t0=$SECONDS
quiet() { grep -v -E "Failed to import|━"; }
pack() { cp $RUN/log.jsonl $RUN/policy.msgpack $RUN/policy.json $RUN/curve.png $RUN/eval_*.md $RES/ 2>/dev/null
         tar czf $OUT/results.tgz -C $WORK results; pack_cache; echo "$1: $((SECONDS - t0)) s"; }
# the persistent compilation cache (setup.sh's JAX_COMPILATION_CACHE_DIR), if it fits what comes back;
# packed after every phase so that a call cut short still returns what it compiled
pack_cache() { tar czf $WORK/jaxcache.tgz -C "$(dirname $JAX_COMPILATION_CACHE_DIR)" "$(basename $JAX_COMPILATION_CACHE_DIR)" 2>/dev/null
  [ "$(stat -c %s $WORK/jaxcache.tgz 2>/dev/null || echo 0)" -lt 16000000 ] && cp $WORK/jaxcache.tgz $OUT/ \
    || echo "jaxcache over 16 MB (or none): not returned"; }
if [ -n "${LEARNING_ARGS:-}" ]; then
  timeout ${LEARNING_S:-150} python3 experiments/bench/bench_learning.py $LEARNING_ARGS --out $RES/bench_learning.md 2>&1 \
    | tee $RES/bench_learning.log | grep -E '^\{|Error' | tail -8 || echo "learning benchmark rc $?"
  pack "phase 1 (learning benchmark)"
fi
pids=()
for h in ${EXPERT_HANDS:-}; do
  timeout ${EXPERT_S:-400} python3 -m xhand_mjx.cli evaluate --expert --hand $h --objects test \
    --points ${POINTS:-1024} --out $RES > $RES/expert_$h.log 2>&1 &
  pids+=($!)
done
if [ -n "${TRAIN_ARGS:-}" ]; then  # unset: the experts' baselines only
  timeout $(awk "BEGIN {print int(${MINUTES:-3} * 60 + 90)}") python3 -m xhand_mjx.cli train --out $RUN $TRAIN_ARGS \
    --minutes ${MINUTES:-3} 2>&1 | quiet | tee $RES/train.log | tail -25 || echo "training rc $?"
  pack "phase 2 (training)"
  last=$(ls $RUN/checkpoints 2>/dev/null | grep -E '^[0-9]+$' | sort -n | tail -1)  # not orbax's temporary folders
  if grep -q '"portable": true' $RUN/checkpoints/$last.json 2>/dev/null; then
    tar czf $WORK/run.tgz -C $WORK run/run.json run/log.jsonl run/policy.json run/policy.msgpack \
      run/checkpoints/$last run/checkpoints/$last.json
    [ "$(stat -c %s $WORK/run.tgz)" -lt 16000000 ] && cp $WORK/run.tgz $OUT/ || echo "run.tgz over 16 MB: not returned"
  else
    echo "no portable checkpoint (TRAIN_ARGS without --portable?): the run stays on this machine"
  fi
fi
if [ -n "${TRANSFER_HAND:-}" ]; then  # stage 2 beside phase 3: the run's policy frozen, the new hand's adapter trains
  ( timeout ${TRANSFER_S:-300} python3 -m xhand_mjx.cli transfer --run $RUN --hand $TRANSFER_HAND --out $WORK/transfer \
      ${TRANSFER_ARGS:-} 2>&1 | quiet | tail -6
    timeout ${EVAL_S:-120} python3 -m xhand_mjx.cli evaluate --run $WORK/transfer --hand $TRANSFER_HAND --objects test 2>&1 \
      | quiet | tail -42; cp $WORK/transfer/eval_*.md $RES/ ) > $RES/transfer_$TRANSFER_HAND.log 2>&1 &
  pids+=($!)
fi
for h in ${EVAL_HANDS:-}; do
  timeout ${EVAL_S:-120} python3 -m xhand_mjx.cli evaluate --run $RUN --hand $h --objects test > $RES/policy_$h.log 2>&1 &
  pids+=($!)
done
for p in "${pids[@]}"; do wait $p || echo "a background job ended with rc $?"; done
for f in $RES/expert_*.log $RES/policy_*.log $RES/transfer_*.log; do [ -e "$f" ] && { echo "== $f"; quiet < $f | tail -42; }; done
pack "phase 3 (evaluations)"
ls -la $OUT
