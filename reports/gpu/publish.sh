#!/usr/bin/env bash
# Everything a card's published page shows, in one command, sealed into one archive.
#
#   reports/gpu/publish.sh OUT [--device gpu|cpu] [--backends "warp torch opencl"]
#       [--scenarios "table1 table2 fast_paths"] [--parts "run frames figure7 profile"]
#       [--timeout SECONDS] [--frames N] [--small] [--allow-dirty] [--resume] [--no-pack]
#
# Runs, each part under its own time limit (--timeout, default 900 s) so that a slow or hung
# backend cannot take the others' time: every scenario on every backend (`linkbench run
# SCENARIO --backend B --device D`: Tables 1 and 2, the bandwidth floor, derived figures), the
# dynamic scene on every backend (`linkbench animate dynamic --mode fast --results`), Figure 7
# (on the first backend) and `linkbench profile B --case fast` on every backend. Then writes
# OUT/<date>-<card>.tar.gz: the raw run directories, frame results, profiles, Figure 7, each
# part's log, and archive.json (card, driver, clocks, versions, commit, whether the tree was
# clean, switches, this command, start and end, every part with its status: ok, failed or
# timeout). The page is then `linkbench report OUT/<date>-<card>.tar.gz --site DIR`.
#
# A tree with uncommitted changes is refused before anything runs (--allow-dirty publishes it,
# marked dirty). --device cpu runs the same on the CPU backends (reference warp torch opencl);
# --small shrinks the dynamic scene's render and Figure 7 for a quick check. LINKBENCH_PYTHON
# names the Python to use (default python).
#
# A publication may take longer than one sitting: the parts run in OUT/staging, and --no-pack
# leaves them there unsealed. --resume continues OUT/staging (its begin record kept): parts that
# ended ok are skipped, a failed or timed-out part runs again in place of its old line. So
# `publish.sh OUT --parts run --no-pack` then `publish.sh OUT --resume` publishes one archive.
set -uo pipefail

usage="usage: $0 OUT [--device gpu|cpu] [--backends LIST] [--scenarios LIST] [--parts LIST]"
usage+=" [--timeout S] [--frames N] [--small] [--allow-dirty] [--resume] [--no-pack]"
out=${1:?$usage}
shift
device=gpu backends="" scenarios="table1 table2 fast_paths" kinds="run frames figure7 profile"
limit=900 frames=36 small=0 dirty=() resume=0 seal=1
while (( $# )); do
    case $1 in
        --device) device=${2:?$usage}; shift 2 ;;
        --backends) backends=${2:?$usage}; shift 2 ;;
        --scenarios) scenarios=${2:?$usage}; shift 2 ;;
        --parts) kinds=${2:?$usage}; shift 2 ;;
        --timeout) limit=${2:?$usage}; shift 2 ;;
        --frames) frames=${2:?$usage}; shift 2 ;;
        --small) small=1; shift ;;
        --allow-dirty) dirty=(--allow-dirty); shift ;;
        --resume) resume=1; shift ;;
        --no-pack) seal=0; shift ;;
        *) echo "$0: unknown option $1; $usage" >&2; exit 2 ;;
    esac
done
if [[ -z $backends ]]; then
    if [[ $device == cpu ]]; then backends="reference warp torch opencl"
    else backends="warp torch opencl"; fi
fi
python=${LINKBENCH_PYTHON:-python}
export PYTHONPATH="$(realpath "$(dirname "$0")/../.."):${PYTHONPATH:-}"  # this checkout's framework
unset LINKBENCH_COMMIT  # the runs record git's commit, the one begin checks
mkdir -p "$out" && out=$(realpath "$out")
staging="$out/staging"
if (( resume )); then
    [[ -f $staging/begin.json ]] || { echo "$0: --resume: no $staging/begin.json" >&2; exit 2; }
elif [[ -e $staging ]]; then
    echo "$0: $staging exists (an unfinished publication): pass --resume, or remove it" >&2
    exit 2
fi
mkdir -p "$staging/logs" "$staging/runs" "$staging/frames" "$staging/figure7" "$staging/profile"
command="reports/gpu/publish.sh OUT --device $device --backends '$backends' --scenarios"
command+=" '$scenarios' --parts '$kinds' --timeout $limit --frames $frames"
(( small )) && command+=" --small"
if (( resume )); then
    echo "$command --resume" >> "$staging/resumed.txt"
else
    "$python" -m framework archive begin "$staging" --device "$device" --command "$command" \
        "${dirty[@]}" || { rm -rf "$staging"; exit 2; }
fi

stamp() { date -u +%Y-%m-%dT%H:%M:%S+00:00; }
finished() {  # NAME: whether parts.tsv has NAME ended ok; drops a line of NAME that did not
    local tsv="$staging/parts.tsv"
    [[ -f $tsv ]] || return 1
    awk -F '\t' -v n="$1" '$1 == n && $3 == 0 { found = 1 } END { exit !found }' "$tsv" \
        && return 0
    awk -F '\t' -v n="$1" '$1 != n' "$tsv" > "$tsv.new" && mv "$tsv.new" "$tsv"
    return 1
}
part() {  # NAME KIND COMMAND...: runs COMMAND under the limit, appends its line to parts.tsv
    local name=$1 kind=$2 started code
    shift 2
    if finished "$name"; then echo "== $name: ended ok before, kept"; return; fi
    started=$(stamp)
    echo "== $name ($kind), at most $limit s"
    # in the staging directory, so that every recorded command names its outputs relatively
    (cd "$staging" && timeout --kill-after=30 "$limit" "$@" > "logs/$name.txt" 2>&1)
    code=$?
    local shown="$*"
    printf '%s\t%s\t%s\t%s\t%s\t%s\n' "$name" "$kind" "$code" "$started" "$(stamp)" \
        "${shown//"$python -m framework"/linkbench}" >> "$staging/parts.tsv"
    echo "   exit $code"
}
wants() { [[ " $kinds " == *" $1 "* ]]; }
run=("$python" -m framework)
size=() figure=(--repeats 5)
(( small )) && size=(--size 64x64) figure=(--bins 16 --many 1/64 --few 1/16 --size 32)

if wants run; then
    for scenario in $scenarios; do
        label=$(basename "$scenario" .yaml)  # a shipped name, or a scenario file's name
        [[ -f $scenario ]] && scenario=$(realpath "$scenario")
        for backend in $backends; do
            part "$label-$backend" run "${run[@]}" run "$scenario" --backend "$backend" \
                --device "$device" --out "runs/$label-$backend"
        done
    done
fi
if wants frames; then
    for backend in $backends; do
        part "dynamic-$backend" frames "${run[@]}" animate dynamic --backend "$backend" \
            --device "$device" --mode fast --frames "$frames" --warmup 3 "${size[@]}" \
            --out "logs/dynamic-$backend.gif" --results "frames/dynamic-$backend"
        rm -f "$staging/logs/dynamic-$backend.gif"  # the movie is not a figure; keep it small
    done
fi
if wants figure7; then
    first=${backends%% *}
    part figure7 figure7 "${run[@]}" figure7 --backend "$first" --device "$device" \
        "${figure[@]}" --out figure7/figure7.png --report figure7/figure7.md
fi
if wants profile; then
    for backend in $backends; do
        part "profile-$backend" profile "${run[@]}" profile "$backend" --device "$device" \
            --case fast --out "profile/profile-$backend.json"
    done
fi
if (( ! seal )); then
    echo "unsealed: $staging (continue with --resume)"
    exit 0
fi
"$python" -m framework archive pack "$staging" --out "$out"
