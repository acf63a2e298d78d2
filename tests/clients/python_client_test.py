"""clients/python/deformd.py against a real `deformd serve --port 0 --ephemeral`:
    python3 tests/clients/python_client_test.py DEFORMD_BINARY BUNNY_OFF
HTTP calls, typed errors, a WebSocket session (protocol version 2) whose vertex buffer ends bit
for bit equal to the server's PLY download and whose watcher's updates carry the commands sent,
and the frame decoder on every truncation and corruption of real frames."""

import array
import json
import os
import random
import re
import subprocess
import sys
import threading
import time
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "clients", "python"))
import deformd  # noqa: E402

BINARY, BUNNY = sys.argv[1], sys.argv[2]
del sys.argv[1:3]


def record_requests(path):
    """With DEFORMD_RECORD_REQUESTS naming a file (ctest sets it), every text frame the client
    sends (with its session's protocol version, from its last hello) and every HTTP command body
    is appended to it as a JSON line, as the C++ server harness records its requests:
    protocol_schema checks them against the schemas."""
    def record(via, version, text):
        line = {"via": via, "version": version}
        if len(text) <= 65536:
            line["text"] = text
        else:
            line["bytes"] = len(text)
        with open(path, "a", encoding="utf-8") as out:
            out.write(json.dumps(line) + "\n")

    send_frame = deformd.Session._send_frame

    def send_frame_recorded(self, opcode, payload):
        if opcode == 0x1:
            text = payload.decode("utf-8", "replace")
            record("ws", getattr(self, "_recorded_version", 1), text)
            try:
                sent = json.loads(text)
            except ValueError:
                sent = None
            if isinstance(sent, dict) and sent.get("op") == "hello" and sent.get("version") in (1, 2):
                self._recorded_version = sent["version"]
        return send_frame(self, opcode, payload)

    request = deformd.Client._request

    def request_recorded(self, method, path, body=None, *args, **kwargs):
        if method == "POST" and path.endswith("/commands") and body is not None:
            record("http", 1, body.decode("utf-8", "replace"))
        return request(self, method, path, body, *args, **kwargs)

    deformd.Session._send_frame = send_frame_recorded
    deformd.Client._request = request_recorded


if os.environ.get("DEFORMD_RECORD_REQUESTS"):
    record_requests(os.environ["DEFORMD_RECORD_REQUESTS"])


class Server:
    def __init__(self):
        self.process = subprocess.Popen(
            [BINARY, "serve", "--port", "0", "--ephemeral", "--inner", "16", "--outer", "32"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.log = []
        ready = threading.Event()
        self.port = None

        def read():
            for line in self.process.stderr:
                self.log.append(line)
                found = re.search(r"listening on http://127\.0\.0\.1:(\d+)/", line)
                if found:
                    self.port = int(found.group(1))
                if self.port and any("mesh bunny ready" in l for l in self.log):
                    ready.set()

        threading.Thread(target=read, daemon=True).start()
        if not ready.wait(60):
            self.process.kill()
            raise RuntimeError("server did not start: " + "".join(self.log))
        self.url = f"http://127.0.0.1:{self.port}"

    def stop(self):
        self.process.terminate()
        self.process.wait(20)


class PythonClient(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.server = Server()
        cls.api = deformd.Client(cls.server.url)

    @classmethod
    def tearDownClass(cls):
        cls.server.stop()

    def test_http_calls_and_typed_errors(self):
        ids = {m["id"] for m in self.api.meshes()}
        self.assertIn("bunny", ids)
        with open(BUNNY, "rb") as f:
            summary = self.api.upload("py-up", f.read(), "off", inner=8, outer=8)
        self.assertEqual(summary["id"], "py-up")
        ready = self.api.wait_ready("py-up")
        self.assertEqual(ready["vertices"], 1839)
        reply = self.api.command("py-up", {"op": "move", "points": [{"point": 1, "by": [0, 0, 0.1]}]})
        self.assertEqual(reply["revision"], 1)
        self.assertEqual(reply["type"], "reply")
        self.assertEqual([(p["point"], p["id"]) for p in reply["points"]], [(1, 1)])
        replies = self.api.commands("py-up", [{"op": "undo"}, {"op": "undo"}])
        self.assertEqual(replies[0]["revision"], 2)
        self.assertEqual(replies[1]["error"]["code"], "nothing_to_undo")
        self.assertEqual(replies[1]["type"], "error")
        with self.assertRaises(deformd.UnknownMesh) as caught:
            self.api.mesh("no-such-mesh")
        self.assertEqual(caught.exception.status, 404)
        with self.assertRaises(deformd.BadArgument):
            self.api.command("py-up", {"op": "move", "points": [{"point": 1, "by": [0, 0]}]})
        self.assertEqual(self.api.command("py-up", {"op": "redo"})["revision"], 3)
        with self.assertRaises(deformd.DeformdError) as redo:
            self.api.command("py-up", {"op": "redo"})
        self.assertEqual(redo.exception.code, "nothing_to_redo")
        self.assertEqual(redo.exception.status, 409)
        # Downloads: the tag revalidates until the mesh changes.
        data, tag = self.api.download("py-up", "obj")
        self.assertTrue(data.startswith(b"#") or data.startswith(b"v "))
        self.assertEqual(self.api.download("py-up", "obj", etag=tag), (None, tag))
        self.api.command("py-up", {"op": "undo"})
        again, new_tag = self.api.download("py-up", "obj", etag=tag)
        self.assertIsNotNone(again)
        self.assertNotEqual(new_tag, tag)
        # An earlier revision: the move's (1) is on the redo stack; the redo's (3) was left.
        old, old_tag = self.api.download("py-up", "obj", revision=1)
        self.assertEqual(old, data)
        self.assertIn(".r1.obj.", old_tag)
        with self.assertRaises(deformd.DeformdError) as gone:
            self.api.download("py-up", "obj", revision=3)
        self.assertEqual(gone.exception.status, 409)
        # The version 1 form (a rotate's "id" names its point) is rewritten to `point`.
        rotated = self.api.command("py-up", {"op": "rotate", "id": 2, "axis": [0, 0, 1], "angle": 0.2})
        self.assertEqual([p["point"] for p in rotated["points"]], [2])
        # Several points about a pivot: `id` stays the request id.
        turned = self.api.command("py-up", {"op": "rotate", "points": [1, 2], "axis": [0, 0, 1],
                                            "angle": 0.2, "pivot": [0, 0, 0], "id": "t"})
        self.assertEqual(turned["id"], "t")
        self.assertEqual(sorted(p["point"] for p in turned["points"]), [1, 2])
        # Each control point's weights: every vertex's sum to 1 over all points.
        points = self.api.mesh("py-up")["control_points"]
        sums = {}
        for k in range(len(points)):
            ids, weights = self.api.weights("py-up", k)
            self.assertEqual(list(ids), sorted(set(ids)))
            for v, w in zip(ids, weights):
                self.assertTrue(0 < w <= 1)
                sums[v] = sums.get(v, 0.0) + w
        self.assertEqual(len(sums), self.api.mesh("py-up")["vertices"])
        for total in sums.values():
            self.assertAlmostEqual(total, 1.0, delta=1e-5)
        self.api.delete("py-up")
        with self.assertRaises(deformd.UnknownMesh):
            self.api.mesh("py-up")

    def test_session_buffer_equals_the_download_bit_for_bit(self):
        with self.api.session("bunny") as session, self.api.session("bunny") as watcher:
            self.assertEqual(session.hello["version"], 2)
            self.assertEqual(session.hello["type"], "reply")
            self.assertEqual(session.metadata["type"], "metadata")
            self.assertEqual(session.metadata["control_points"][3]["point"], 3)
            start = watcher.revision
            sent = []
            self.assertEqual(len(session.positions), 3 * 1839)
            self.assertEqual(len(session.triangles), 3 * 3674)
            self.assertEqual(session.positions.tobytes(), self.api.positions("bunny").tobytes())
            last = None
            for k in range(20):
                sent.append({"op": "move", "gesture": "py-drag",
                             "points": [{"point": 3, "to": [0.01 * k, 0.2, 0.1]}]})
                last = session.command(sent[-1])
            sent.append({"op": "rotate", "point": 5, "axis": [0, 0, 1], "angle": 0.3})
            rotated = session.command(sent[-1])
            self.assertEqual(rotated["type"], "reply")
            self.assertEqual([p["point"] for p in rotated["points"]], [5])
            sent.append({"op": "twist", "from": [0, 0, 0], "to": [0, 1, 0], "angle": 0.5})
            twisted = session.command(sent[-1])
            self.assertGreater(twisted["revision"], rotated["revision"])
            self.assertGreater(rotated["revision"], last["revision"])
            session.wait_revision(twisted["revision"])
            watcher.wait_revision(twisted["revision"])
            served = self.api.positions("bunny")
            self.assertEqual(session.positions.tobytes(), served.tobytes())
            self.assertEqual(watcher.positions.tobytes(), served.tobytes())
            updates = [t for t in watcher.texts if t.get("type") == "update"]
            self.assertTrue(updates)
            self.assertTrue(all("op" not in t for t in updates), "version 2 pushes have no op")
            # The updates chain from revision to revision and carry the commands sent.
            base = start
            for update in updates:
                self.assertEqual(update["base_revision"], base)
                self.assertEqual(len(update["commands"]), update["revision"] - base)
                base = update["revision"]
            self.assertEqual(base, twisted["revision"])
            commands = [c for u in updates for c in u["commands"]]
            self.assertEqual([c["op"] for c in commands], [c["op"] for c in sent])
            self.assertEqual(commands[20], sent[20])
            self.assertEqual(commands[0]["points"][0]["point"], 3)
            with self.assertRaises(deformd.BadArgument):
                session.command({"op": "scale", "id": 4, "factor": 0})  # the v1 form: `point` 4
            with self.assertRaises(ValueError):
                session.command({"op": "undo", "id": 9})

    def test_every_truncation_and_corruption_of_real_frames_is_refused(self):
        frames = []
        with deformd.Session(self.server.url) as raw:
            raw.send({"op": "open", "mesh": "pillar", "id": "o"})
            while len(frames) < 2:
                kind, value = raw.receive()
                if kind == "binary":
                    frames.append(value)
            # A DELTA: one control point moved a little.
            raw.send({"op": "move", "points": [{"point": 2, "by": [0, 0, 0.01]}], "id": 1})
            while len(frames) < 3:
                kind, value = raw.receive()
                if kind == "binary":
                    frames.append(value)
        self.assertEqual([f.type for f in frames], [deformd.TRIANGLES, deformd.POSITIONS,
                                                     deformd.DELTA])
        encoded = [encode(f) for f in frames]
        for data in encoded:
            decoded = deformd.decode_frame(data)
            self.assertEqual(encode(decoded), data)
            for cut in range(len(data)):
                with self.assertRaises(deformd.FrameError):
                    deformd.decode_frame(data[:cut])
            with self.assertRaises(deformd.FrameError):
                deformd.decode_frame(data + b"\0\0\0\0")
            rng = random.Random(len(data))
            for _ in range(300):
                corrupt = bytearray(data)
                at = rng.randrange(min(len(data), 48))  # the header and the first values
                corrupt[at] ^= 1 << rng.randrange(8)
                try:
                    frame = deformd.decode_frame(bytes(corrupt))
                except deformd.FrameError:
                    continue
                # Accepted: then it is a frame the protocol allows, and it says what it holds.
                self.assertEqual(encode(frame), bytes(corrupt))


def encode(frame):
    """PROTOCOL.md 2, written here independently of the decoder, to check round trips."""
    import struct
    mesh = frame.mesh.encode()
    padded = (len(mesh) + 3) & ~3
    if frame.type == deformd.TRIANGLES:
        count, body = len(frame.indices) // 3, array.array("I", frame.indices).tobytes()
    elif frame.type == deformd.POSITIONS:
        count, body = len(frame.positions) // 3, frame.positions.tobytes()
    else:
        count = len(frame.ids)
        body = array.array("I", frame.ids).tobytes() + frame.positions.tobytes()
    return (b"DFMD" + struct.pack("<BBHI", 1, frame.type, 0, len(mesh)) + mesh +
            b"\0" * (padded - len(mesh)) +
            struct.pack("<QQII", frame.revision, frame.base_revision, frame.vertex_count, count) +
            body)


if __name__ == "__main__":
    unittest.main(verbosity=2)
