#!/usr/bin/env bash
# A real one-node Slurm (munged, slurmctld, slurmd as plain daemons, no systemd, no cgroups,
# no slurmdbd) on localhost, for the backend tests and for trying `--backend slurm` on one
# machine. `cargo xtask slurm-up|slurm-down|slurm-status` call it; so does `cargo xtask test`.
# The recipe follows ../shared/facts/slurm_single_node.md (tested on Debian 12, slurm-wlm
# 22.05, munge 0.5.15); the comments say which of its pitfalls each step avoids.
#
#   slurm_local.sh up       fresh cluster; returns once the node is idle
#   slurm_local.sh down     cancel every job, stop the daemons this script started
#   slurm_local.sh status   exit 0 iff the daemons run and the node answers
#
# SLURM_LOCAL_DIR (default /tmp/csa-slurm) holds the config, state, spool, logs and PID
# files. Only PIDs recorded there are ever signalled.
set -euo pipefail

DIR=${SLURM_LOCAL_DIR:-/tmp/csa-slurm}
CONF=$DIR/slurm.conf
ETC_CONF=/etc/slurm/slurm.conf
NODE=localhost
PARTITION=debug
export SLURM_CONF=$CONF

say() { echo "slurm_local: $*" >&2; }
die() { say "error: $*"; exit 1; }
pid_of() { [ -s "$DIR/$1.pid" ] && cat "$DIR/$1.pid" || true; }

# A daemon that exited stays a zombie until PID 1 reaps it, and kill -0 still succeeds on a
# zombie: a process is alive while any of its threads is not in state Z.
alive() {
    local pid=${1:-} t
    [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null || return 1
    for t in /proc/"$pid"/task/*/stat; do
        [ "$(awk '{print $3}' "$t" 2>/dev/null)" != Z ] && return 0
    done
    return 1
}

munge_ok() { munge -n 2>/dev/null | unmunge >/dev/null 2>&1; }
node_state() { sinfo -h -N -n "$NODE" -o '%t' 2>/dev/null | head -n1; }

stop_pids() {
    local pid left i
    for pid in "$@"; do alive "$pid" && kill -TERM "$pid" 2>/dev/null || true; done
    for i in $(seq 150); do
        left=""
        for pid in "$@"; do alive "$pid" && left="$left $pid"; done
        [ -z "$left" ] && return 0
        sleep 0.1
    done
    say "still alive 15 s after TERM:$left; sending KILL"
    for pid in $left; do kill -KILL "$pid" 2>/dev/null || true; done
}

write_conf() {
    # The node line comes from what slurmd measures here, so the node is never drained for
    # a CPU or memory mismatch on another machine.
    local hw
    hw=$(slurmd -C | head -n1 | sed -e 's/^NodeName=[^ ]* //')
    cat > "$CONF" <<EOF
# Written by xtask/slurm_local.sh: one node on localhost, no cgroups, no slurmdbd.
ClusterName=csalocal
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
SlurmctldPort=${SLURM_LOCAL_CTLD_PORT:-6817}
SlurmdPort=${SLURM_LOCAL_SLURMD_PORT:-6818}
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$DIR/log/jobcomp.log
MpiDefault=none
MailProg=/bin/true
SchedulerType=sched/backfill
SelectType=select/cons_tres
# CR_Core, not CR_Core_Memory: without DefMemPerCPU every job would take all the memory and
# the array would run one task at a time.
SelectTypeParameters=CR_Core
ReturnToService=2
# Finished jobs stay visible to squeue -t all for an hour: without slurmdbd that is the
# only place their end state can be read.
MinJobAge=3600
NodeName=$NODE NodeAddr=127.0.0.1 $hw State=UNKNOWN
PartitionName=$PARTITION Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
EOF
}

cmd_status() {
    local ok=0 name st
    for name in slurmctld slurmd; do
        if alive "$(pid_of $name)"; then echo "$name: running"; else echo "$name: not running"; ok=1; fi
    done
    if munge_ok; then echo "munge: answering"; else echo "munge: not answering"; ok=1; fi
    st=$([ "$ok" = 0 ] && node_state || true)
    echo "node $NODE: ${st:-unknown}"
    case $st in idle | mix | alloc) ;; *) ok=1 ;; esac
    return $ok
}

cmd_down() {
    local ctld slurmd_pid munged i
    ctld=$(pid_of slurmctld)
    slurmd_pid=$(pid_of slurmd)
    munged=$(pid_of munged)
    # A job's slurmstepd is detached (PPID 1): stopping slurmd alone leaves jobs running.
    if alive "$ctld" && scontrol ping >/dev/null 2>&1; then
        scancel --partition="$PARTITION" 2>/dev/null || true
        for i in $(seq 100); do
            [ -z "$(squeue -h -t R,CG,S 2>/dev/null)" ] && break
            sleep 0.1
        done
    fi
    stop_pids $slurmd_pid $ctld
    stop_pids $munged
    rm -f "$DIR/slurmd.pid" "$DIR/slurmctld.pid" "$DIR/munged.pid"
    if [ "$(readlink "$ETC_CONF" 2>/dev/null || true)" = "$CONF" ]; then rm -f "$ETC_CONF"; fi
    say "down (logs in $DIR/log)"
}

cmd_up() {
    if cmd_status >/dev/null 2>&1; then say "already up"; return 0; fi
    local bin
    for bin in munge munged slurmctld slurmd sinfo sbatch squeue scontrol; do
        command -v "$bin" >/dev/null ||
            die "$bin not found: install slurmctld slurmd slurm-client munge (cargo xtask slurm-up does, as root)"
    done
    [ "$(id -u)" = 0 ] || die "the daemons run as root here (SlurmUser=root); run as root"
    if [ -d "$DIR" ]; then cmd_down >/dev/null 2>&1 || true; fi
    mkdir -p "$DIR"
    local t0 i
    t0=$(date +%s%3N)
    # munged refuses to run as root with the packaged, munge-owned directories, and needs
    # /run/munge, which only systemd-tmpfiles would have made. A munged that already
    # answers is reused and never stopped.
    if ! munge_ok; then
        install -d -o munge -g munge -m 0755 /run/munge
        if [ ! -s /etc/munge/munge.key ]; then
            install -d -o munge -g munge -m 0700 /etc/munge
            runuser -u munge -- mungekey --create --keyfile=/etc/munge/munge.key
        fi
        runuser -u munge -- /usr/sbin/munged --pid-file=/run/munge/munged.pid
        for i in $(seq 100); do munge_ok && break; sleep 0.1; done
        munge_ok || die "munged did not answer; see /var/log/munge/munged.log"
        cp /run/munge/munged.pid "$DIR/munged.pid"
    fi
    # Fresh state each time: job ids restart at 1; the last run's logs move to log.prev.
    rm -rf "$DIR/state" "$DIR/spool" "$DIR/log.prev"
    if [ -d "$DIR/log" ]; then mv "$DIR/log" "$DIR/log.prev"; fi
    mkdir -p "$DIR/state" "$DIR/spool" "$DIR/log"
    write_conf
    # Clients without SLURM_CONF look for /etc/slurm/slurm.conf, and then try DNS.
    if [ ! -e "$ETC_CONF" ] || [ "$(readlink "$ETC_CONF" || true)" = "$CONF" ]; then
        mkdir -p "$(dirname "$ETC_CONF")"
        ln -sfn "$CONF" "$ETC_CONF"
    else
        say "$ETC_CONF is not ours; clients need SLURM_CONF=$CONF"
    fi
    slurmctld -f "$CONF"
    # slurmd started before slurmctld listens registers about a second later.
    for i in $(seq 200); do scontrol ping >/dev/null 2>&1 && break; sleep 0.05; done
    # Another cluster on the same port would answer the ping: ours must be the one alive.
    alive "$(pid_of slurmctld)" || {
        tail -n 20 "$DIR/log/slurmctld.log" >&2 || true
        die "slurmctld exited (is port ${SLURM_LOCAL_CTLD_PORT:-6817} taken by another Slurm?)"
    }
    slurmd -f "$CONF" -N "$NODE"
    local deadline st
    deadline=$(($(date +%s) + ${SLURM_LOCAL_TIMEOUT:-60}))
    while :; do
        st=$(node_state || true)
        case $st in idle | mix | alloc) break ;; esac
        if [ "$(date +%s)" -ge "$deadline" ]; then
            say "node not idle after ${SLURM_LOCAL_TIMEOUT:-60} s (state '${st:-none}')"
            tail -n 20 "$DIR/log/slurmctld.log" "$DIR/log/slurmd.log" >&2 || true
            cmd_down || true
            exit 1
        fi
        sleep 0.2
    done
    alive "$(pid_of slurmd)" || die "slurmd exited; see $DIR/log/slurmd.log"
    say "up: node $NODE $st after $(($(date +%s%3N) - t0)) ms; SLURM_CONF=$CONF"
}

case ${1:-} in
    up) cmd_up ;;
    down) cmd_down ;;
    status) cmd_status ;;
    *)
        echo "usage: $0 up|down|status" >&2
        exit 64
        ;;
esac
