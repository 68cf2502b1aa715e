#!/usr/bin/env bash
# A throw-away single-node Slurm cluster on this machine, for trying `snowpen sweep --slurm`
# and for the test in tests/slurm/run-test.sh. Needs root and Debian's packages:
#
#   tests/slurm/cluster.sh install   # apt-get install slurm-wlm munge (client, slurmctld, slurmd)
#   tests/slurm/cluster.sh start     # munged + slurmctld + slurmd, one node, all its CPUs
#   source <(tests/slurm/cluster.sh env)   # SLURM_CONF for sbatch/squeue/… in this shell
#   tests/slurm/cluster.sh stop      # stops the three daemons it started (by their pid files)
#
# Everything lives under $SNOWPEN_SLURM_DIR (default /tmp/snowpen-slurm): slurm.conf, the munge
# key and socket, state, spool and logs. Nothing under /etc is changed and no systemd is used;
# the daemons run as root. Ports: $SNOWPEN_SLURM_PORT (slurmctld, default 6817) and the next one
# (slurmd). Node CPUs: $SNOWPEN_SLURM_CPUS (default: all, from nproc).
set -euo pipefail

DIR=${SNOWPEN_SLURM_DIR:-/tmp/snowpen-slurm}
PORT=${SNOWPEN_SLURM_PORT:-6817}
CPUS=${SNOWPEN_SLURM_CPUS:-$(nproc)}
NODE=snowpen-node

die() { echo "cluster.sh: $*" >&2; exit 1; }

can_install() {
    [ "$(id -u)" = 0 ] || { echo "not root"; return 1; }
    command -v apt-get >/dev/null 2>&1 || { echo "no apt-get"; return 1; }
}

install() {
    if command -v sbatch >/dev/null && command -v slurmctld >/dev/null \
        && command -v slurmd >/dev/null && command -v munged >/dev/null; then
        return 0
    fi
    why=$(can_install) || die "cannot install slurm-wlm and munge: $why"
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y --no-install-recommends slurm-wlm munge </dev/null >"${TMPDIR:-/tmp}/snowpen-slurm-apt.log" 2>&1 \
        || { apt-get update </dev/null >/dev/null 2>&1 \
            && apt-get install -y --no-install-recommends slurm-wlm munge </dev/null >"${TMPDIR:-/tmp}/snowpen-slurm-apt.log" 2>&1; } \
        || die "apt-get install slurm-wlm munge failed (log: ${TMPDIR:-/tmp}/snowpen-slurm-apt.log)"
}

write_conf() {
    mkdir -p "$DIR"/{state,spool,log,munge}
    chmod 700 "$DIR/munge"
    [ -s "$DIR/munge/munge.key" ] || { dd if=/dev/urandom of="$DIR/munge/munge.key" bs=1024 count=1 status=none; chmod 400 "$DIR/munge/munge.key"; }
    local mem_mb host
    mem_mb=$(awk '/MemTotal/ { printf "%d", $2 / 1024 * 0.8 }' /proc/meminfo)
    host=$(hostname -s)
    cat >"$DIR/slurm.conf" <<CONF
# Written by snowpen tests/slurm/cluster.sh: one node, no accounting, no cgroups.
ClusterName=snowpen-test
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$PORT
SlurmdPort=$((PORT + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$DIR/munge/munge.socket
CredType=cred/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
JobRequeue=1
KillWait=5
MinJobAge=600
SlurmdTimeout=60
NodeName=$NODE NodeHostname=$host NodeAddr=127.0.0.1 CPUs=$CPUS RealMemory=$mem_mb State=UNKNOWN
PartitionName=debug Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
CONF
}

alive() { [ -s "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

start() {
    install
    write_conf
    export SLURM_CONF="$DIR/slurm.conf"
    if ! alive "$DIR/munged.pid"; then
        munged --force --key-file="$DIR/munge/munge.key" --socket="$DIR/munge/munge.socket" \
            --pid-file="$DIR/munged.pid" --log-file="$DIR/log/munged.log" \
            --seed-file="$DIR/munge/munge.seed" || die "munged did not start (log: $DIR/log/munged.log)"
    fi
    alive "$DIR/slurmctld.pid" || slurmctld || die "slurmctld did not start (log: $DIR/log/slurmctld.log)"
    alive "$DIR/slurmd.pid" || slurmd -N "$NODE" || die "slurmd did not start (log: $DIR/log/slurmd.log)"
    # Wait until the node takes jobs.
    for _ in $(seq 60); do
        state=$(sinfo -h -N -n "$NODE" -o %t 2>/dev/null || true)
        case $state in idle*|mix*|alloc*) echo "cluster up: node $NODE ($CPUS CPUs), SLURM_CONF=$SLURM_CONF"; return 0 ;; esac
        sleep 1
    done
    die "node $NODE did not come up (state '${state:-?}'; logs in $DIR/log)"
}

stop() {
    for d in slurmd slurmctld munged; do
        if alive "$DIR/$d.pid"; then
            pid=$(cat "$DIR/$d.pid")
            kill "$pid"
            for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        fi
        rm -f "$DIR/$d.pid"
    done
}

case ${1:-} in
    install) install ;;
    start) start ;;
    stop) stop ;;
    env) echo "export SLURM_CONF=$DIR/slurm.conf" ;;
    can-install) can_install ;;
    *) die "usage: $0 install|start|stop|env|can-install" ;;
esac
