"""`cyclemanip bench`: CycleManip against LeRobot's policies on the cyclic benchmark, by one command.

    cyclemanip bench --tasks bottle_shaking,block_hammering \\
        --methods cyclemanip,cyclemanip_no_progress,cyclemanip_no_history,diffusion,act --preset cpu --out DIR

(`--tasks all`: the eight tasks, in the order of the paper's table.) For every task: generate (or reuse) the
dataset; for every method: train it with the real `lerobot-train` on the same data with the same step budget,
then evaluate it with `cyclemanip eval` (the real `lerobot-eval` plus cycle reports) on the same seeds, whose
commanded counts cover N = 1..8 evenly. Writes into DIR:

    settings.json                    machine, preset and every setting
    datasets/<task>/                 the LeRobotDatasets
    train/<task>/<method>/           lerobot-train outputs (train.log, checkpoints)
    eval/<task>/<method>/            eval_info.json, cycle_reports.jsonl, cycle_metrics.json, videos/
    validation/<task>/<method>/      a chunk-smoothing policy's candidate executions on the validation seeds
    eval_as_trained/<task>/<method>/ the same evaluation under the execution it was trained with, where the
                                     validation chose another one
    results.md, results.json         Suc (%) and Cyc per task and method (+ episodes, seeds, steps), the paper's
                                     table layout (tasks as columns, an average), what the run cost
    timeline.jsonl, cost.json        each child process's wall time (added up over resumes) and their sums
    invocations/                     each `cyclemanip bench` invocation's wall time, kept while it runs (a
                                     cut-off run still counts, up to its last 10-s beat)
    efficiency.md                    params, train step time, peak memory, select_action latency; x diffusion
    plots/*.png                      success by N, counted-vs-commanded confusion, loss curves, progress accuracy

Resumable: a finished dataset, training or evaluation is reused; a training cut off mid-way resumes from its
last checkpoint with `--resume=true`. The report covers every task and method finished in DIR, not only this
invocation's: `--tasks X` in a folder that holds other tasks reruns X and keeps their rows. Presets: `smoke` (minutes; checks the pipeline, asserts nothing about
success), `cpu` (state only, 14k steps of a 28k-step cosine: the issue-11 comparison on 2 cores, see
docs/results.md for what it costs), `cpu_cloud` (the same from point clouds, what a robot with a depth camera
has) and its variants (`_noisy`, `_28k`, `_seed1001`, `_progress_weight_0.02`, `_960`, `_per_task`: presets.py
says what each changes), `paper` (GPU scale). A preset's `per_task` gives one task its own demonstrations, noise
or steps, the same for every method of that task.

Modules: presets.py (what each preset trains and how each method is called), steps.py (dataset, train,
validate, evaluate, one step each), report.py (tables and plots), extrapolate.py, run.py (the whole run).
"""
