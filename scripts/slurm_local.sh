#!/usr/bin/env bash
# A real single-node SLURM on this machine, for the `sweep --slurm` test: installs Debian's
# slurm-wlm and munge when missing (root only), writes a localhost-only slurm.conf
# (proctrack/linuxproc, no cgroups, ports 16817/16818) under $BC3_SLURM_DIR (default
# /tmp/bc3-slurm), and starts munged, slurmctld and slurmd.
#
#   eval "$(scripts/slurm_local.sh start)"   # prints `export SLURM_CONF=...`
#   scripts/slurm_local.sh stop
#
# Prints why and exits 3 when SLURM cannot run here (not root and not installed, no apt).
set -euo pipefail
dir="${BC3_SLURM_DIR:-/tmp/bc3-slurm}"
conf="$dir/slurm.conf"
say() { echo "slurm_local: $*" >&2; }

stop() {
  # Only our daemons: a stale pid file may name a recycled PID.
  for name in slurmd slurmctld; do
    pidfile="$dir/$name.pid"
    [ -f "$pidfile" ] || continue
    pid="$(cat "$pidfile")"
    if [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = "$name" ]; then kill "$pid" 2>/dev/null || true; fi
    rm -f "$pidfile"
  done
  sleep 1
}

start() {
  if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
      say "slurm-wlm/munge are not installed and cannot be installed here (needs root and apt-get)"
      exit 3
    fi
    say "installing slurm-wlm and munge (Debian packages)"
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends slurm-wlm munge; } >&2 \
      || { say "apt-get install slurm-wlm munge failed"; exit 3; }
  fi
  mkdir -p "$dir/state" "$dir/spool"
  # munge: a key, its run directory, the daemon as its own user.
  if [ ! -f /etc/munge/munge.key ]; then mungekey -c >&2; chown munge:munge /etc/munge/munge.key; fi
  mkdir -p /run/munge /var/log/munge /var/lib/munge
  chown munge:munge /run/munge /var/log/munge /var/lib/munge
  if ! pgrep -x munged >/dev/null; then
    su -s /bin/sh munge -c munged >&2 || { say "munged did not start"; exit 3; }
  fi
  local host
  host="$(hostname)"
  cat > "$conf" <<EOF
ClusterName=bc3test
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
# A requeued job waits cred_expire seconds before it may start again (default 120 s): the
# requeue test would spend two idle minutes there. 5 s is ample on one node.
AuthInfo=cred_expire=5
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
SlurmctldPort=16817
SlurmdPort=16818
ReturnToService=2
MpiDefault=none
KillWait=30
NodeName=$host CPUs=$(nproc) RealMemory=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1100 )) State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
  stop
  SLURM_CONF="$conf" slurmctld -f "$conf" >&2 || { say "slurmctld did not start: see $dir/slurmctld.log"; exit 3; }
  SLURM_CONF="$conf" slurmd -f "$conf" >&2 || { say "slurmd did not start: see $dir/slurmd.log"; exit 3; }
  for _ in $(seq 1 30); do
    if SLURM_CONF="$conf" sinfo -h -o %t 2>/dev/null | grep -q idle; then
      echo "export SLURM_CONF=$conf"
      return 0
    fi
    sleep 1
  done
  say "the node did not become idle within 30 s: see $dir/slurmd.log"
  exit 3
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  *) echo "usage: $0 start|stop" >&2; exit 2 ;;
esac
