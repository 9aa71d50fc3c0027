#!/usr/bin/env bash
# Written by csa's Slurm backend: after the array (afterany), merges every seed
# file into the run's outputs, or fails naming the units still missing.
#SBATCH --job-name=csa:stack-residual/sweep-phase-pixel-gain:merge
#SBATCH --output=/work/main/results/stack-residual/sweep-phase-pixel-gain/slurm/1/logs/merge_%j.log
#SBATCH --chdir=/work/main
#SBATCH --cpus-per-task=1
set -euo pipefail
exec '/tmp/csa-bench' merge --submission '/work/main/results/stack-residual/sweep-phase-pixel-gain/slurm/1/submission.json'
