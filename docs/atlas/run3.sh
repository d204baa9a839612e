#!/bin/sh
# Pass 2 after run2.sh: the noisy maps at the full size (10 seeds a cell), into logs/atlas-full.
cd /work/wt/atlas
export PYTHONPATH=/tmp/atlas-src2 MUJOCO_GL=egl
. /work/main/.venv/bin/activate
while kill -0 10356 2>/dev/null; do sleep 5; done
L=nl-mimo-fel,mimo-fel,ilc,direct-inverse
for SPEC in "encoder-noise" "lag-jitter"; do
  echo "=== $SPEC full start $(date -u +%FT%TZ) $(uptime)"
  /usr/bin/time -v python /tmp/atlas-src2/scripts/atlas.py $SPEC --size full --learners $L --out logs/atlas-full $RESUME
  echo "=== $SPEC full end rc=$? $(date -u +%FT%TZ) $(uptime)"
done
echo "=== all done $(date -u +%FT%TZ)"
