"""A deliberately slow Foxglove client for `nighthawk bench record`: subscribes to every channel over
`foxglove.sdk.v1` and then reads one message a second, so the server's backlog for it fills and
overflows. The graph must not notice."""

import asyncio
import json
import sys
import time

import websockets


async def main(port: int) -> None:
    deadline = time.monotonic() + 30
    while True:
        try:
            socket = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                                              max_size=None, max_queue=1)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)
    async with socket:
        subscribed = False
        while True:
            message = await socket.recv()
            if isinstance(message, str) and not subscribed:
                op = json.loads(message)
                if op.get("op") == "advertise":
                    subs = [{"id": i + 1, "channelId": c["id"]} for i, c in enumerate(op["channels"])]
                    await socket.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    subscribed = True
            elif subscribed:
                await asyncio.sleep(1.0)


if __name__ == "__main__":
    asyncio.run(main(int(sys.argv[1])))
