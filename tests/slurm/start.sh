#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, for trying safedrive's Slurm launcher on a workstation and for the
# tests that submit to a real cluster (tests/test_slurm.py). Needs root, and Debian or Ubuntu for the packages.
#   tests/slurm/start.sh          # install what is missing, write the config, start munge and both daemons
#   tests/slurm/start.sh stop     # stop them again
# It writes /etc/slurm/slurm.conf for this host (the old one is kept as slurm.conf.before-safedrive), keeps its
# state and logs in /var/lib/safedrive-slurm, and waits until the node is idle. Jobs go to partition cpu (the
# default); a job in partition urgent preempts them (PreemptMode=REQUEUE, GraceTime=30).
set -euo pipefail
STATE=/var/lib/safedrive-slurm
CONF=/etc/slurm/slurm.conf

stop() {
    for daemon in slurmd slurmctld; do pkill -x "$daemon" 2>/dev/null || true; done
    pkill -x munged 2>/dev/null || true
}

if [ "${1:-}" = stop ]; then
    stop
    echo "slurm: stopped"
    exit 0
fi
[ "$(id -u)" = 0 ] || { echo "slurm: needs root (sudo $0)" >&2; exit 1; }

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null; then
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurmctld slurmd slurm-client munge >/dev/null
fi

host=$(hostname -s)
cpus=$(nproc)
memory=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 * 9 / 10 ))  # MB, a tenth left to the system
mkdir -p "$STATE/ctld" "$STATE/d" /etc/slurm
if [ -f "$CONF" ] && ! grep -q "written by safedrive" "$CONF"; then cp "$CONF" "$CONF.before-safedrive"; fi
cat > "$CONF" <<CONFIG
# written by safedrive's tests/slurm/start.sh: a single-node cluster on $host
ClusterName=safedrive
SlurmctldHost=$host
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/d
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=$STATE/slurmctld.log
SlurmdLogFile=$STATE/slurmd.log
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobRequeue=1
MinJobAge=300
NodeName=$host CPUs=$cpus RealMemory=$memory State=UNKNOWN
PreemptType=preempt/partition_prio
PreemptMode=REQUEUE
PartitionName=cpu Nodes=$host Default=YES MaxTime=INFINITE State=UP PriorityTier=1 PreemptMode=REQUEUE GraceTime=30
PartitionName=urgent Nodes=$host MaxTime=INFINITE State=UP PriorityTier=2 PreemptMode=OFF
CONFIG

stop
mkdir -p /run/munge /var/log/munge /var/lib/munge
[ -f /etc/munge/munge.key ] || { dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key 2>/dev/null; }
chown -R munge:munge /etc/munge /run/munge /var/log/munge /var/lib/munge
chmod 400 /etc/munge/munge.key
runuser -u munge -- /usr/sbin/munged
slurmctld
slurmd

for _ in $(seq 60); do
    if [ "$(sinfo -h -N -o %T 2>/dev/null | head -1)" = idle ]; then
        echo "slurm: node $host idle ($cpus CPUs, $memory MB), partitions cpu (default) and urgent (preempts cpu)"
        exit 0
    fi
    sleep 1
done
echo "slurm: the node did not become idle in 60 s; see $STATE/slurmctld.log and $STATE/slurmd.log" >&2
exit 1
