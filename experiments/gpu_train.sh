#!/bin/bash
# One lent-GPU call for issue 6, in three phases:
#   1. (LEARNING_ARGS set) experiments/bench_learning.py alone on the card, so its timings are clean;
#   2. a joint training run (`xhand train $TRAIN_ARGS --minutes $MINUTES`) while the scripted
#      experts of EXPERT_HANDS are scored on the test objects beside it (`xhand evaluate --expert`:
#      mostly CPU compile; their env programs land in the JAX cache for phase 3);
#   3. the trained policy scored on the test objects for EVAL_HANDS, one process per hand.
# Every table goes through `xhand evaluate`: the same envs, physics and 8 x 3 grid.
#   LEARNING_ARGS="--batches 256,1024 --buffer 0 --train-hands=" TRAIN_ARGS="--hands shadow,allegro ..." \
#     MINUTES=3 EXPERT_HANDS="shadow allegro" EVAL_HANDS="shadow allegro" bash experiments/gpu_train.sh
# The training state (with its replay) stays on the host. Back under $OUT: results.tgz (the
# tables, the run's log.jsonl and policy.*) and jaxcache.tgz.
# Only for the team's lent-GPU calls: carry .whl and gpu_carry/cache (see gpu_setup.sh).
source experiments/gpu_setup.sh
export PYTHONUNBUFFERED=1
RUN=/tmp/run
RES=/tmp/results
mkdir -p $RES
logs=$(mktemp -d)
t0=$SECONDS
quiet() { grep -v -i -E "warp|━"; }
if [ -n "${LEARNING_ARGS:-}" ]; then
  timeout ${LEARNING_S:-150} python3 experiments/bench_learning.py $LEARNING_ARGS --out $RES/bench_learning.md 2>&1 \
    | grep -E '^\{|Error' | tail -8
  echo "phase 1 (learning benchmark): $((SECONDS - t0)) s"
fi
for h in ${EXPERT_HANDS:-}; do
  timeout ${EXPERT_S:-400} python3 -m xhand_mjx.cli evaluate --expert --hand $h --objects test \
    --points ${POINTS:-1024} --out $RES > $logs/expert_$h.log 2>&1 &
done
timeout ${TRAIN_S:-450} python3 -m xhand_mjx.cli train --out $RUN $TRAIN_ARGS --minutes ${MINUTES:-5} 2>&1 | quiet | tail -25
echo "phase 2 (training): $((SECONDS - t0)) s"
cp $RUN/log.jsonl $RUN/policy.msgpack $RUN/policy.json $RES/ 2>/dev/null
for h in ${EVAL_HANDS:-}; do
  timeout ${EVAL_S:-200} python3 -m xhand_mjx.cli evaluate --run $RUN --hand $h --objects test > $logs/policy_$h.log 2>&1 &
done
wait
cp $RUN/eval_*.md $RES/ 2>/dev/null
for f in $logs/*.log; do [ -e "$f" ] && { echo "== $f"; quiet < $f | tail -42; }; done
echo "phase 3 (evaluations): $((SECONDS - t0)) s"
tar czf $OUT/results.tgz -C /tmp results
tar czf $OUT/jaxcache.tgz -C /tmp jaxcache 2>/dev/null
ls -la $OUT $RES
