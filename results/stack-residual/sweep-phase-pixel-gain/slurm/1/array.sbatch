#!/usr/bin/env bash
# Written by csa's Slurm backend. Array task i computes units i*1 .. i*1+0
# of submission.json (120 units) through `csa unit`, the code a local run calls.
#SBATCH --job-name=csa:stack-residual/sweep-phase-pixel-gain
#SBATCH --array=0-119
#SBATCH --output=/work/main/results/stack-residual/sweep-phase-pixel-gain/slurm/1/logs/unit_%A_%a.log
#SBATCH --chdir=/work/main
#SBATCH --cpus-per-task=1
set -euo pipefail
exec '/tmp/csa-bench' unit --submission '/work/main/results/stack-residual/sweep-phase-pixel-gain/slurm/1/submission.json' --index "$SLURM_ARRAY_TASK_ID" --threads "${SLURM_CPUS_PER_TASK:-1}"
