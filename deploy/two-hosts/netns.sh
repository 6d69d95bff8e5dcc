#!/bin/sh
# Two network namespaces joined by a veth pair: a robot host and a station host on one
# machine, for trying the two-host layout and for the tests. Needs root.
#
#   deploy/two-hosts/netns.sh up [PREFIX]        PREFIX-robot (10.77.0.1), PREFIX-station (10.77.0.2)
#   deploy/two-hosts/netns.sh cut [PREFIX]       the link down (a cable pulled)
#   deploy/two-hosts/netns.sh restore [PREFIX]   the link up again
#   deploy/two-hosts/netns.sh down [PREFIX]      both namespaces gone
#
# Run a program on a host with: ip netns exec PREFIX-robot COMMAND ...
# PREFIX defaults to "ep"; give another to run two pairs at once (at most 10 characters).
set -eu
cmd=${1:-}
p=${2:-ep}
R="$p-robot"
S="$p-station"
VR="$p-r"
VS="$p-s"
case "$cmd" in
up)
    ip netns add "$R"
    ip netns add "$S"
    ip link add "$VR" type veth peer name "$VS"
    ip link set "$VR" netns "$R"
    ip link set "$VS" netns "$S"
    ip -n "$R" addr add 10.77.0.1/24 dev "$VR"
    ip -n "$S" addr add 10.77.0.2/24 dev "$VS"
    for n in "$R" "$S"; do ip -n "$n" link set lo up; done
    ip -n "$R" link set "$VR" up
    ip -n "$S" link set "$VS" up
    echo "up: $R 10.77.0.1 <-> $S 10.77.0.2"
    ;;
cut) ip -n "$R" link set "$VR" down ;;
restore) ip -n "$R" link set "$VR" up ;;
down)
    ip netns del "$R" 2>/dev/null || true
    ip netns del "$S" 2>/dev/null || true
    ;;
*)
    echo "usage: $0 up|cut|restore|down [PREFIX]" >&2
    exit 2
    ;;
esac
