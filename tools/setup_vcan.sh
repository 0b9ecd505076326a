#!/usr/bin/env bash
# Create the virtual SocketCAN interface vcan0 (a real Linux box with the vcan module).
# Idempotent: an existing interface is kept, only set to classic CAN and up.
# Usage: sudo tools/setup_vcan.sh [name]       (default vcan0)
set -euo pipefail
name="${1:-vcan0}"
modprobe vcan
if ! ip link show "$name" >/dev/null 2>&1; then
  ip link add dev "$name" type vcan
fi
if ! ip -o link show "$name" | grep -q ' mtu 16 '; then
  ip link set "$name" down     # a vcan's MTU can only change while it is down
  ip link set "$name" mtu 16   # classic CAN frames only
fi
ip link set up "$name"
ip -details link show "$name"
