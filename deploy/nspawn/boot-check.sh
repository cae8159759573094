#!/usr/bin/env bash
# The cell under a real systemd as PID 1: installs the .deb into a Debian root file system
# made from Debian's own packages, boots it with systemd-nspawn, and inside it starts
# evgest@cell1.target, reads what systemd says of the five units, their sandbox and their
# shared RuntimeDirectory, kills the framer with SIGKILL (restart) and stops the classifier
# with SIGSTOP (watchdog), then powers off. Prints the container's report.
#
#   debootstrap --variant=minbase --include=systemd,systemd-sysv,dbus trixie ROOT http://deb.debian.org/debian
#   deploy/nspawn/boot-check.sh ROOT target/debian/evgest_*.deb
set -euo pipefail
root=${1:?usage: boot-check.sh ROOT DEB}
deb=${2:?usage: boot-check.sh ROOT DEB}
cp "$deb" "$root/tmp/evgest.deb"
chroot "$root" dpkg -i /tmp/evgest.deb >/dev/null
install -m 0755 /dev/stdin "$root/usr/local/sbin/cell-check" <<'CHECK'
#!/bin/bash
exec > /var/tmp/cell-check.txt 2>&1
unit() { systemctl show -p "$2" --value "evgest-$1@cell1.service"; }
echo "pid1 $(cat /proc/1/comm) $(systemctl --version | head -1)"
systemctl start evgest@cell1.target
sleep 10
for s in acquire framer classifier bridge monitor; do
  pid=$(unit $s MainPID)
  echo "unit $s state=$(unit $s ActiveState)/$(unit $s SubState) type=$(unit $s Type) watchdog=$(unit $s WatchdogUSec) user=$(stat -c %U /proc/$pid) nonewprivs=$(awk '/^NoNewPrivs/ {print $2}' /proc/$pid/status) seccomp=$(awk '/^Seccomp:/ {print $2}' /proc/$pid/status) capeff=$(awk '/^CapEff/ {print $2}' /proc/$pid/status)"
done
echo "runtime_dir $(stat -c '%U %a' /run/evgest) iceoryx2_files $(ls /run/evgest/iceoryx2 | wc -l)"
echo "exposure $(systemd-analyze security evgest-framer@cell1.service --no-pager 2>&1 | tail -1)"
before=$(unit framer MainPID)
kill -9 "$before"
sleep 6
echo "sigkill framer was=$before now=$(unit framer MainPID) restarts=$(unit framer NRestarts) state=$(unit framer ActiveState)"
before=$(unit classifier MainPID)
kill -STOP "$before"
sleep 12
echo "sigstop classifier was=$before now=$(unit classifier MainPID) restarts=$(unit classifier NRestarts) state=$(unit classifier ActiveState) result=$(unit classifier Result)"
journalctl --no-pager -o cat -u 'evgest-*' | grep -E "ready \(|Watchdog timeout|Main process exited|Scheduled restart" | sed 's/^/journal /'
echo "done"
systemctl poweroff
CHECK
cat > "$root/etc/systemd/system/cell-check.service" <<'UNIT'
[Unit]
Description=evgest cell check under systemd (deploy/nspawn/boot-check.sh)
After=multi-user.target
[Service]
Type=oneshot
ExecStart=/usr/local/sbin/cell-check
[Install]
WantedBy=multi-user.target
UNIT
chroot "$root" systemctl enable cell-check.service >/dev/null 2>&1
rm -f "$root/var/tmp/cell-check.txt"
rm -rf "$root"/var/log/journal/*
# No machined or D-Bus on the host side: --register=no --keep-unit.
timeout 240 systemd-nspawn -D "$root" --boot --register=no --keep-unit -q >"$root/var/tmp/console.txt" 2>&1 || true
chroot "$root" systemctl disable cell-check.service >/dev/null 2>&1
if [ ! -s "$root/var/tmp/cell-check.txt" ]; then
    echo "the container did not run the check; its console:" >&2
    tail -40 "$root/var/tmp/console.txt" >&2
    exit 1
fi
cat "$root/var/tmp/cell-check.txt"
