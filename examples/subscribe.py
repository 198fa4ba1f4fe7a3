"""Print every squealguard message (events, alarms, status) of a monitor listening on tcp/127.0.0.1:7447.

Run: ``python examples/subscribe.py [ENDPOINT] [KEY_EXPR]`` (defaults: tcp/127.0.0.1:7447, squealguard/**).
"""

import json
import sys
import time

import zenoh

endpoint = sys.argv[1] if len(sys.argv) > 1 else "tcp/127.0.0.1:7447"
key_expr = sys.argv[2] if len(sys.argv) > 2 else "squealguard/**"

config = zenoh.Config()
config.insert_json5("mode", '"peer"')
config.insert_json5("listen/endpoints", "[]")  # listen nowhere; just dial the monitor
config.insert_json5("connect/endpoints", json.dumps([endpoint]))
config.insert_json5("scouting/multicast/enabled", "false")


def show(sample: zenoh.Sample) -> None:
    message = json.loads(sample.payload.to_string())
    body = message.get("event") or message.get("status")
    print(sample.key_expr, message["schema"], message["schema_version"], json.dumps(body)[:160], flush=True)


with zenoh.open(config) as session, session.declare_subscriber(key_expr, show):
    for reply in session.get("squealguard/*/state"):  # the current state, once
        if reply.ok is not None:
            print(reply.ok.key_expr, reply.ok.payload.to_string()[:160])
    try:
        while True:
            time.sleep(1)
    except KeyboardInterrupt:
        pass
