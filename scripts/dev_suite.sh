#!/usr/bin/env bash
# The development suite of issue 34 at today's defaults (docs/method.md, "The rule for a wider development suite"):
# 14 tasks, 9 methods x 5 seeds each, one sweep directory per task under OUT. Every sweep resumes: run it again
# after an interruption and only the missing runs are computed. It takes about 35 hours of a 2-core machine
# (docs/results.md), so run it in the background and name the tasks to run a part:
#
#   scripts/dev_suite.sh OUT                      # every task, in the order below
#   scripts/dev_suite.sh OUT gridworld_maze acrobot
#   WORKERS=1 scripts/dev_suite.sh OUT highway_quick
#   METHODS=ours-auto,darc scripts/dev_suite.sh OUT walker2d_footjnt_medium   # some methods only
#
# The classic-control tasks read source data that `shiftrl source-data` makes into DATA (default OUT/data; built
# once, seed 0). A run's id includes that file's path: the committed records were made with DATA=/work/runs/data.
# Nothing here chooses anything: the rule is applied afterwards to the committed records
# (`shiftrl report docs/runs/dev_suite_contradicted_choice`). There `source`, `target` and `bc`, which read no
# target share, keep their records from sweeps made at the share before today's (a choice task's `only`).
set -euo pipefail

if [[ $# -lt 1 || $1 == -h || $1 == --help ]]; then
    sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
fi
OUT=$1
shift
SHIFTRL=${SHIFTRL:-shiftrl}
WORKERS=${WORKERS:-2}
DATA=${DATA:-$OUT/data}
METHODS=${METHODS:-source,target,darc,darc-filtered,h2o,bc,ours,ours-auto,ours-evidence}
COMMON=(--methods "$METHODS" --seeds 0,1,2,3,4 --workers "$WORKERS" -q)
ALL=(gridworld_paper gridworld_maze gridworld_detour gridworld_disjoint gridworld_comb
    mountaincar acrobot
    highway_quick highway_budget highway_paper
    walker2d_footjnt_medium halfcheetah_morph_thigh_medium halfcheetah_gravity_0.5)
TASKS=("${ALL[@]}")
if [[ $# -gt 0 ]]; then TASKS=("$@"); fi
for task in "${TASKS[@]}"; do  # every name checked before the first run starts
    if [[ " ${ALL[*]} " != *" $task "* ]]; then
        echo "dev_suite.sh: unknown task '$task' (expected one of: ${ALL[*]})" >&2
        exit 2
    fi
done

classic_data() {  # $1: env id, $2: file
    if [[ ! -f $2 ]]; then
        mkdir -p "$(dirname "$2")"
        "$SHIFTRL" source-data --env "$1" --n 100000 --seed 0 --out "$2"
    fi
}

run_task() {
    local task=$1 dir=$OUT/$1
    case $task in
    gridworld_*)
        "$SHIFTRL" gridworld --layouts "${task#gridworld_}" --preset paper "${COMMON[@]}" --out "$dir" ;;
    mountaincar)
        classic_data shiftrl/MountainCarContinuous-v0 "$DATA/mountaincar_source.npz"
        "$SHIFTRL" transfer --source "$DATA/mountaincar_source.npz" --target-env shiftrl/MountainCarContinuous-v0 \
            --env-kwargs '{"power": 0.0006}' --initial-steps 2000 --preset quick "${COMMON[@]}" --out "$dir" ;;
    acrobot)
        classic_data shiftrl/Acrobot-v0 "$DATA/acrobot_source.npz"
        "$SHIFTRL" transfer --source "$DATA/acrobot_source.npz" --target-env shiftrl/Acrobot-v0 \
            --env-kwargs '{"link_mass_2": 2.0}' --initial-steps 2000 --preset quick "${COMMON[@]}" --out "$dir" ;;
    highway_quick) "$SHIFTRL" highway --preset quick "${COMMON[@]}" --out "$dir" ;;
    highway_budget) "$SHIFTRL" highway --preset quick --budgets 200,1000 "${COMMON[@]}" --out "$dir" ;;
    highway_paper) "$SHIFTRL" highway --preset paper "${COMMON[@]}" --out "$dir" ;;
    walker2d_footjnt_medium)
        "$SHIFTRL" mujoco --task walker2d-kinematic-footjnt-medium --preset quick "${COMMON[@]}" --out "$dir" ;;
    halfcheetah_morph_thigh_medium)
        "$SHIFTRL" mujoco --task halfcheetah-morph-thigh-medium --preset quick "${COMMON[@]}" --out "$dir" ;;
    halfcheetah_gravity_0.5)
        "$SHIFTRL" mujoco --task halfcheetah-gravity-0.5 --preset paper "${COMMON[@]}" --out "$dir" ;;
    esac
}

for task in "${TASKS[@]}"; do
    echo "$(date -u +'%F %T') $task"
    run_task "$task"
done
echo "$(date -u +'%F %T') done"
