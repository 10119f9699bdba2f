"""An independent Foxglove WebSocket client (the `websockets` package and
`protobuf`; nothing of this project) for tests/tests/foxglove.rs.

Connects to the live view, subscribes to /scene, /robots and /events,
decodes each SceneUpdate with the protobuf schema the server advertises,
and waits until it has seen (1) the graph (sent every few seconds; scene
entities persist) and then a scene update holding every node of the map
and every live robot, and (2) an /events log line saying a robot was lost.
Prints one JSON object with what it saw; exits 1 if the time ran out first.

usage: watch_fleet.py URL NODES ROBOTS TIMEOUT_S
"""

import asyncio
import base64
import json
import struct
import sys
import time

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SUBPROTOCOL = "foxglove.sdk.v1"


def scene_class(channel):
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


async def connect(url, deadline):
    while True:
        try:
            return await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None)
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)


async def watch(url, nodes, robots, timeout_s):
    deadline = time.monotonic() + timeout_s
    seen = {
        "subprotocol": None,
        "server": None,
        "channels": {},
        "scenes": 0,
        "full_scene": None,
        "robots_docs": 0,
        "events": [],
        "lost_event": None,
    }
    ws = await connect(url, deadline)
    seen["subprotocol"] = ws.subprotocol
    subs = {}
    classes = {}
    live = None
    async with ws:
        while time.monotonic() < deadline:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=max(0.1, deadline - time.monotonic()))
            except (asyncio.TimeoutError, websockets.ConnectionClosed):
                break
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg["op"] == "serverInfo":
                    seen["server"] = msg.get("name")
                elif msg["op"] == "advertise":
                    wanted = []
                    for ch in msg["channels"]:
                        seen["channels"][ch["topic"]] = ch.get("schemaName")
                        if ch["topic"] in ("/scene", "/robots", "/events"):
                            sid = len(subs) + 1
                            subs[sid] = ch
                            if ch["encoding"] == "protobuf":
                                classes[sid] = scene_class(ch)
                            wanted.append({"id": sid, "channelId": ch["id"]})
                    if wanted:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))
                continue
            if raw[0] != 1:
                continue
            sid, _log_time = struct.unpack_from("<IQ", raw, 1)
            payload = raw[13:]
            ch = subs.get(sid)
            if ch is None:
                continue
            topic = ch["topic"]
            if topic == "/robots":
                doc = json.loads(payload)
                seen["robots_docs"] += 1
                live = sorted(r["id"] for r in doc["robots"] if not r["lost"] and r["x_m"] is not None)
            elif topic == "/scene":
                scene = classes[sid].FromString(payload)
                seen["scenes"] += 1
                ents = {e.id: e for e in scene.entities}
                # The graph and legend come every few seconds and persist.
                if "graph" in ents:
                    seen["edges"] = len(ents["graph"].lines[0].points) // 2
                if "legend" in ents:
                    seen["legend"] = ents["legend"].texts[0].text
                spheres = len(ents["nodes"].spheres) if "nodes" in ents else 0
                drawn = sorted(
                    int(e.id.split("-")[1])
                    for e in scene.entities
                    if e.id.startswith("robot-") and e.arrows and "lost" not in e.texts[0].text
                )
                if (
                    seen["full_scene"] is None
                    and "nodes" in ents
                    and spheres == nodes
                    and len(drawn) == robots
                    and live is not None
                    and drawn == live
                    and "edges" in seen
                ):
                    seen["full_scene"] = {
                        "spheres": spheres,
                        "texts": len(ents["nodes"].texts),
                        "robots": drawn,
                        "frame_id": ents["nodes"].frame_id,
                        "edges": seen["edges"],
                        "legend": seen["legend"],
                    }
            elif topic == "/events":
                log = classes[sid].FromString(payload)
                seen["events"].append({"name": log.name, "level": log.level, "message": log.message})
                if " lost" in log.message and seen["lost_event"] is None:
                    seen["lost_event"] = log.message
            if seen["full_scene"] and seen["lost_event"]:
                break
    print(json.dumps(seen))
    return 0 if seen["full_scene"] and seen["lost_event"] else 1


if __name__ == "__main__":
    url, nodes, robots, timeout_s = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
    sys.exit(asyncio.run(watch(url, nodes, robots, timeout_s)))
