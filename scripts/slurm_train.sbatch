#!/bin/bash
# Multi-node DDP training under SLURM: `mkdir -p outputs/slurm && sbatch scripts/slurm_train.sbatch [overrides ...]`
# (SLURM does not create the folder of --output).
# One task per GPU; Lightning reads the rank and world size from SLURM. The run folder is
# outputs/train/slurm-<job id>: a requeued job (pre-emption, time limit) keeps its id, finds its
# folder and resumes from last.ckpt (ckpt_path=last). On SIGUSR1, which --signal sends 120 s before
# the time limit, Lightning requeues the job; the SIGTERM that then ends it makes the run save
# last.ckpt at its last step (PreemptionCheckpoint). Lightning's own hpc_ckpt_<n>.ckpt, written on
# SIGUSR1 into the run folder, is not read. Edit the resources to your cluster.
#SBATCH --job-name=mononerf
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=4
#SBATCH --gpus-per-node=4
#SBATCH --cpus-per-task=8
#SBATCH --mem=0
#SBATCH --time=24:00:00
#SBATCH --requeue
#SBATCH --signal=SIGUSR1@120
#SBATCH --output=outputs/slurm/%j.out

set -euo pipefail
srun python train.py trainer=ddp trainer.num_nodes="${SLURM_JOB_NUM_NODES}" \
    trainer.devices="${SLURM_NTASKS_PER_NODE}" ckpt_path=last "$@"
