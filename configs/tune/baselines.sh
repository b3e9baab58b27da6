#!/bin/sh
# The same tuning budget for every controller: each one's default search space
# (trapctl/controllers/tunable.py), 40 trials of TPE in batches of 8, seed 0, minimising the mean
# ISE over the paper's three circles and its eight; the square is held out. Then the eight and
# the square compared with every controller at its defaults and tuned (docs/tune.md).
#
#   sh configs/tune/baselines.sh [OUT]        # OUT: default tunes/baselines
#   TRIALS=16 sh configs/tune/baselines.sh    # a smaller budget (the first 16 trials of the same study)
#
# Measured on a shared 2-core machine: c1-c4, euler and tanh 15-30 s each, preview-gn 0.5-1.5 min,
# nmpc 14 min, ltv-mpc 66 min (under a load of ~10: much less on idle cores); nmpc and ltv-mpc
# need trapctl[mpc]. Run it again to continue: a finished study is kept, an interrupted one resumed.
set -eu
out=${1:-tunes/baselines}
trials=${TRIALS:-40}
specs="configs/circle.yaml configs/circle-r2.yaml configs/circle-r2.5.yaml configs/eight.yaml"
tuned=""
for v in c1 c2 c3 c4 euler tanh preview-gn ltv-mpc nmpc; do
    if [ -f "$out/$v/best.yaml" ]; then
        :  # done
    elif [ -f "$out/$v/study.yaml" ]; then
        trapctl tune --resume "$out/$v" --quiet
    else
        # shellcheck disable=SC2086 # $specs is a list of paths
        trapctl tune $specs --controller "$v" --trials "$trials" --batch 8 --seed 0 \
            --holdout configs/square.yaml --out "$out/$v" --quiet
    fi
    tuned="$tuned --tuned $out/$v"
done
for spec in eight square; do
    # shellcheck disable=SC2086
    trapctl compare "configs/$spec.yaml" --controllers c1,c2,c3,c4,euler,tanh,preview-gn,ltv-mpc,nmpc \
        $tuned --out "$out/$spec-compare" --force --quiet
done
