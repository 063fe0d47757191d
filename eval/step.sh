# Sourced by eval/reproduce.sh and eval/rollout_success.sh: their cached steps. Needs DRY_RUN set.

step() {  # DONE LOG COMMAND...: runs COMMAND into LOG unless DONE exists; a dry run prints it
    local done=$1 log=$2
    shift 2
    if [[ $DRY_RUN == 1 ]]; then  # one write per line: steps run in the background print at once
        printf '%s\n' "$(printf '%q ' "$@" | sed 's/ $//')"
        return
    fi
    if [[ -e $done ]]; then
        echo "[done] $done"
        return
    fi
    mkdir -p "$(dirname "$log")"
    echo "[run] $* > $log"
    "$@" > "$log" 2>&1
}
