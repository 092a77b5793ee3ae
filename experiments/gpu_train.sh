#!/bin/bash
# One lent-GPU call of issue 6's training run: the scripted experts' baseline on the test objects
# (in the background: its compiles are CPU work), a joint training run, then the trained policy
# on the test objects, every table through `xhand evaluate` (the same envs, physics and grid).
#   TRAIN_ARGS="--hands shadow,allegro --envs 256 ..." MINUTES=5 EVAL_HANDS="shadow allegro" \
#     EXPERT_HANDS="shadow allegro" bash experiments/gpu_train.sh
# The training state (with its replay) stays on the host; what comes back under $OUT (at most 8
# files): results/ the expert tables, run/ log.jsonl, policy.*, the policy's tables.
# Only for the team's lent-GPU calls: carry .whl and gpu_carry/cache (see gpu_setup.sh).
source experiments/gpu_setup.sh
export PYTHONUNBUFFERED=1
RUN=/tmp/run
mkdir -p $OUT/results $OUT/run
logs=$(mktemp -d)
t0=$SECONDS
for h in ${EXPERT_HANDS:-}; do
  timeout ${EXPERT_S:-400} python3 -m xhand_mjx.cli evaluate --expert --hand $h --objects test \
    --points ${POINTS:-1024} --out $OUT/results > $logs/expert_$h.log 2>&1 &
done
timeout ${TRAIN_S:-450} python3 -m xhand_mjx.cli train --out $RUN $TRAIN_ARGS --minutes ${MINUTES:-5} \
  2>&1 | grep -v -i -E "warp|━" | tail -25
echo "training done: $((SECONDS - t0)) s"
cp $RUN/log.jsonl $RUN/policy.msgpack $RUN/policy.json $OUT/run/ 2>/dev/null
for h in ${EVAL_HANDS:-}; do
  timeout ${EVAL_S:-200} python3 -m xhand_mjx.cli evaluate --run $RUN --hand $h --objects test 2>&1 \
    | grep -v -i -E "warp|━" | tail -40
  cp $RUN/eval_${h}_*.md $OUT/run/ 2>/dev/null
  echo "after evaluating $h: $((SECONDS - t0)) s"
done
wait
for f in $logs/*.log; do [ -e "$f" ] && { echo "== $f"; grep -v -i -E "warp|━" $f | tail -45; }; done
echo "all done: $((SECONDS - t0)) s"
