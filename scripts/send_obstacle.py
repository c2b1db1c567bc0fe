#!/usr/bin/env python3
"""Send one obstacle update to a flying ``gcs-bezier fly --obstacle-feed HOST:PORT``.

The obstacle is in the fleet frame (NED metres about the mission origin); the service adds it
(or moves the one with its id) from the moment it arrives and replans the fleet around it.

    python scripts/send_obstacle.py 127.0.0.1:9870 balloon --center 2 -1.5 -5 --radius 0.8
    python scripts/send_obstacle.py 127.0.0.1:9870 walker --center 0 5 -5 --radius 1 \\
        --velocity 0 -1 0 --type cylinder
"""

from __future__ import annotations

import argparse
import json
import socket


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("feed", metavar="HOST:PORT", help="the service's --obstacle-feed")
    p.add_argument("id", help="obstacle id (an update with the same id moves it)")
    p.add_argument("--type", choices=["sphere", "cylinder"], default="sphere")
    p.add_argument("--center", type=float, nargs=3, required=True, metavar=("N", "E", "D"))
    p.add_argument("--radius", type=float, required=True, help="keep-out radius, m")
    p.add_argument("--velocity", type=float, nargs=3, metavar=("VN", "VE", "VD"))
    p.add_argument("--t", type=float, help="mission time the centre was measured at")
    args = p.parse_args(argv)
    host, _, port = args.feed.rpartition(":")
    update = {"id": args.id, "type": args.type, "center": args.center, "radius": args.radius}
    if args.velocity:
        update["velocity"] = args.velocity
    if args.t is not None:
        update["t"] = args.t
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(json.dumps(update).encode(), (host or "127.0.0.1", int(port)))
    print(f"sent to {host or '127.0.0.1'}:{port}: {json.dumps(update)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
