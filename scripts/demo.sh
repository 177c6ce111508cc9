#!/usr/bin/env bash
# The main job on a fresh machine: set up, generate a small cycle-labelled dataset of each task with the
# scripted experts and print its cycle statistics, then run the shipped trained cyclemanip policy
# (checkpoints/cloud/, else checkpoints/cpu/) in closed loop on a fresh seed: a video, its cycle report and a rerun recording in
# outputs/demo/. Extra arguments go to `cyclemanip demo`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
exec .venv/bin/cyclemanip demo "$@"
