#!/bin/sh
# Train generation TO on from generation FROM's final checkpoint under a STEPS-step schedule,
# with the settings every generation since gen1 shares (the commands of
# engine.evaluation.export.COMMANDS): copies train_runs/FROM/ckpt.pt to train_runs/TO/ckpt.pt
# unless TO already has a checkpoint, which it then resumes (bit for bit). Runs $PYTHON, or
# python on PATH (the virtual environment's, e.g. PYTHON=.venv/bin/python).
# Usage: sh train_runs/continue.sh FROM TO STEPS
set -e
[ $# -eq 3 ] || { echo "usage: sh train_runs/continue.sh FROM TO STEPS" >&2; exit 2; }
export OMP_WAIT_POLICY=PASSIVE NUMBA_THREADING_LAYER=workqueue
if [ ! -f "train_runs/$2/ckpt.pt" ]; then
  if [ ! -f "train_runs/$1/ckpt.pt" ]; then
    echo "train_runs/$1/ckpt.pt is missing: checkpoints are not kept in git; run train_runs/$1.sh first (it trains $1 again, bit for bit) or copy a kept checkpoint there" >&2
    exit 2
  fi
  mkdir -p "train_runs/$2" && cp "train_runs/$1/ckpt.pt" "train_runs/$2/ckpt.pt"
fi
"${PYTHON:-python}" -m engine.model.train "train_runs/$2" --steps "$3" --warmup 700 --batch-size 256 --lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250
