# Sourced by the eval/*.sh scripts: their cached steps. Needs DRY_RUN set.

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

step_marked() {  # MARKER LOG COMMAND...: step, for a command whose outputs appear before it ends (a trainer
    local marker=$1  # that checkpoints as it goes): MARKER is written once COMMAND has succeeded
    step "$@"
    [[ $DRY_RUN == 1 || -e $marker ]] || touch "$marker"
}
