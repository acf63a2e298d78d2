"""deformd client for Python 3.9+, standard library only.

HTTP API (PROTOCOL.md 3) through urllib, and a WebSocket session (PROTOCOL.md 1, 2) through a
small RFC 6455 client over `socket`, that decodes every binary frame into `array('f')` /
`array('I')` and keeps the mesh's vertex buffer. Errors raise `DeformdError` subclasses carrying
the protocol's error code. Sessions speak protocol version 2: they say
{"op":"hello","version":2}, name control points `point` and tell replies from pushes by the
messages' "type".

    import deformd
    api = deformd.Client("http://127.0.0.1:8080")
    with api.session("bunny") as s:
        reply = s.command({"op": "move", "points": [{"point": 3, "by": [0, 0, 0.1]}]})
        s.wait_revision(reply["revision"])
        assert s.positions == api.positions("bunny")
"""

import array
import base64
import hashlib
import json
import math
import os
import socket
import ssl
import struct
import sys
import time
import urllib.error
import urllib.parse
import urllib.request

__all__ = [
    "Client", "Session", "Frame", "decode_frame", "DeformdError", "FrameError", "BadJson",
    "BadArgument", "UnknownMesh", "NotReady", "Busy", "TooLarge", "Unauthorized", "Forbidden",
    "NotFound", "ConnectionClosed", "PROTOCOL_VERSION",
]

PROTOCOL_VERSION = 2  # the WebSocket protocol version sessions speak (PROTOCOL.md)

# ---------------------------------------------------------------- errors


class DeformdError(Exception):
    """An error the server answered: `code` (PROTOCOL.md 1.4), `message`, HTTP `status` or None."""

    def __init__(self, code, message, status=None):
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message
        self.status = status


class BadJson(DeformdError): pass
class BadArgument(DeformdError): pass
class UnknownMesh(DeformdError): pass
class NotReady(DeformdError): pass
class Busy(DeformdError): pass
class TooLarge(DeformdError): pass
class Unauthorized(DeformdError): pass
class Forbidden(DeformdError): pass
class NotFound(DeformdError): pass


class FrameError(ValueError):
    """A binary frame that is not as PROTOCOL.md 2 says."""


class ConnectionClosed(ConnectionError):
    """The WebSocket closed (by the server, or the network)."""


_ERRORS = {
    "bad_json": BadJson, "bad_argument": BadArgument, "unknown_mesh": UnknownMesh,
    "not_ready": NotReady, "busy": Busy, "too_large": TooLarge, "unauthorized": Unauthorized,
    "forbidden": Forbidden, "not_found": NotFound,
}


def _raise_error(error, status=None):
    code = str(error.get("code", "unknown")) if isinstance(error, dict) else "unknown"
    message = str(error.get("message", "")) if isinstance(error, dict) else str(error)
    raise _ERRORS.get(code, DeformdError)(code, message, status)


# ---------------------------------------------------------------- binary frames

TRIANGLES, POSITIONS, DELTA = 1, 2, 3
_LITTLE = sys.byteorder == "little"


def _floats(data, offset, count):
    values = array.array("f")
    values.frombytes(data[offset:offset + 4 * count])
    if not _LITTLE:
        values.byteswap()
    return values


def _uints(data, offset, count):
    values = array.array("I")
    if values.itemsize != 4:
        values = array.array("L")
    values.frombytes(data[offset:offset + 4 * count])
    if not _LITTLE:
        values.byteswap()
    return values


class Frame:
    """A decoded frame: `type` (TRIANGLES, POSITIONS, DELTA), `mesh`, `revision`,
    `base_revision`, `vertex_count`; `indices` (TRIANGLES), `positions` (POSITIONS), or `ids`
    and `positions` of the changed vertices (DELTA)."""

    __slots__ = ("type", "mesh", "revision", "base_revision", "vertex_count", "indices", "ids",
                 "positions")

    def __init__(self, **fields):
        for name in self.__slots__:
            setattr(self, name, fields.get(name))


def decode_frame(data):
    """Decodes one binary frame; raises FrameError for anything PROTOCOL.md 2 does not allow
    (every size is checked before it is used: safe for untrusted input)."""
    data = bytes(data)
    if len(data) < 12:
        raise FrameError(f"{len(data)} bytes: shorter than a header")
    if data[:4] != b"DFMD":
        raise FrameError("no DFMD magic")
    version, kind, flags, length = struct.unpack_from("<BBHI", data, 4)
    if version != 1:
        raise FrameError(f"version {version}")
    if kind not in (TRIANGLES, POSITIONS, DELTA):
        raise FrameError(f"type {kind}")
    if flags != 0:
        raise FrameError(f"flags {flags}")
    if not 1 <= length <= 64:
        raise FrameError(f"mesh id length {length} not in 1..64")
    padded = (length + 3) & ~3
    header = 12 + padded + 24
    if len(data) < header:
        raise FrameError(f"{len(data)} bytes: shorter than its header ({header})")
    if any(data[12 + length:12 + padded]):
        raise FrameError("mesh id padding not zero")
    try:
        mesh = data[12:12 + length].decode("ascii")
    except UnicodeDecodeError:
        raise FrameError("mesh id not ASCII") from None
    revision, base, vertices, count = struct.unpack_from("<QQII", data, 12 + padded)
    per_item = {TRIANGLES: 12, POSITIONS: 12, DELTA: 16}[kind]
    if len(data) != header + per_item * count:
        raise FrameError(f"{len(data)} bytes, expected {header + per_item * count}")
    frame = Frame(type=kind, mesh=mesh, revision=revision, base_revision=base,
                  vertex_count=vertices)
    if kind == TRIANGLES:
        if base != revision:
            raise FrameError("TRIANGLES: base_revision differs from revision")
        frame.indices = _uints(data, header, 3 * count)
        if frame.indices and max(frame.indices) >= vertices:
            raise FrameError("TRIANGLES: an index beyond the vertices")
    elif kind == POSITIONS:
        if base != revision or count != vertices:
            raise FrameError("POSITIONS: base_revision or count wrong")
        frame.positions = _floats(data, header, 3 * count)
    else:
        if base >= revision:
            raise FrameError("DELTA: base_revision not below revision")
        frame.ids = _uints(data, header, count)
        previous = -1
        for i in frame.ids:
            if i <= previous or i >= vertices:
                raise FrameError("DELTA: ids not strictly ascending below the vertex count")
            previous = i
        frame.positions = _floats(data, header + 4 * count, 3 * count)
    values = frame.positions if frame.positions is not None else ()
    if not all(map(math.isfinite, values)):
        raise FrameError("a position that is not finite")
    return frame


# ---------------------------------------------------------------- HTTP


def _parse_binary_ply_positions(data):
    end = data.find(b"end_header\n")
    if end < 0:
        raise ValueError("PLY: no end_header")
    lines = [line.strip() for line in data[:end].decode("latin-1").split("\n")]
    if "format binary_little_endian 1.0" not in lines:
        raise ValueError("PLY: not binary little-endian")
    vertices = None
    for line in lines:
        if line.startswith("element vertex "):
            vertices = int(line.split()[2])
            break
    if vertices is None:
        raise ValueError("PLY: no vertex element")
    # deformd's PLY: vertex element first, x y z as float (then nx ny nz): PROTOCOL.md 3.
    props = []
    in_vertex = False
    for line in lines:
        if line.startswith("element "):
            in_vertex = line.startswith("element vertex ")
        elif in_vertex and line.startswith("property "):
            props.append(line.split())
    if any(p[1] != "float" for p in props) or [p[2] for p in props[:3]] != ["x", "y", "z"]:
        raise ValueError("PLY: vertices are not float x y z first")
    stride = 4 * len(props)
    body = data[end + len("end_header\n"):]
    if len(body) < stride * vertices:
        raise ValueError("PLY: truncated")
    out = array.array("f")
    for i in range(vertices):
        out.frombytes(body[i * stride:i * stride + 12])
    if not _LITTLE:
        out.byteswap()
    return out


class Client:
    """The HTTP API of one server. `token`: the edit or read token (Authorization: Bearer)."""

    def __init__(self, url="http://127.0.0.1:8080", token=None, timeout=60.0):
        self.url = url.rstrip("/")
        self.token = token
        self.timeout = timeout

    def _request(self, method, path, body=None, content_type=None, headers=None):
        request = urllib.request.Request(self.url + path, data=body, method=method)
        if content_type:
            request.add_header("Content-Type", content_type)
        if self.token:
            request.add_header("Authorization", "Bearer " + self.token)
        for name, value in (headers or {}).items():
            request.add_header(name, value)
        try:
            with urllib.request.urlopen(request, timeout=self.timeout) as response:
                return response.status, dict(response.headers), response.read()
        except urllib.error.HTTPError as error:
            payload = error.read()
            try:
                parsed = json.loads(payload)
            except ValueError:
                parsed = None
            if isinstance(parsed, dict) and isinstance(parsed.get("error"), dict):
                _raise_error(parsed["error"], error.code)
            if error.code == 304:
                return 304, dict(error.headers), b""
            raise DeformdError("http", f"HTTP {error.code}: {payload[:200]!r}", error.code)

    def _json(self, method, path, body=None):
        data = None if body is None else json.dumps(body).encode()
        _, _, payload = self._request(method, path, data, "application/json" if data else None)
        return json.loads(payload)

    @staticmethod
    def _id(mesh):
        return urllib.parse.quote(mesh, safe="")

    def meshes(self):
        """GET /api/meshes: the summaries."""
        return self._json("GET", "/api/meshes")["meshes"]

    def mesh(self, mesh):
        """GET /api/meshes/{id}: the summary, with the metadata once ready."""
        return self._json("GET", "/api/meshes/" + self._id(mesh))

    def upload(self, mesh, data, format="off", **options):
        """PUT /api/meshes/{id}: a mesh file (obj, off, ply, stl); `options` are the model
        options (inner=, outer=, ...). Returns the summary; the precompute runs on."""
        query = "?" + urllib.parse.urlencode(options) if options else ""
        if format not in _TYPES:
            raise ValueError(f"format: one of {', '.join(_TYPES)}")
        _, _, payload = self._request("PUT", "/api/meshes/" + self._id(mesh) + query, bytes(data),
                                      _TYPES[format])
        return json.loads(payload)

    def wait_ready(self, mesh, timeout=120.0):
        """Polls the summary until the mesh is ready; raises DeformdError when it failed."""
        deadline = time.monotonic() + timeout
        while True:
            summary = self.mesh(mesh)
            if summary.get("state") == "ready":
                return summary
            if summary.get("state") == "failed":
                _raise_error(summary.get("error", {"code": "failed", "message": "failed"}))
            if time.monotonic() > deadline:
                raise TimeoutError(f"mesh {mesh} not ready within {timeout} s")
            time.sleep(0.05)

    def delete(self, mesh):
        """DELETE /api/meshes/{id}."""
        self._request("DELETE", "/api/meshes/" + self._id(mesh))

    def command(self, mesh, command):
        """POST one command; returns its reply ({"type": "reply", ...}; its poses carry `point`
        and, deprecated, the same number as `id`), raises its error. Control points are named
        `point` (see Session.command; the version 1 `id` forms are rewritten the same way)."""
        reply = self._json("POST", "/api/meshes/" + self._id(mesh) + "/commands",
                           _wire_command(command, request_id_allowed=True))
        if "error" in reply:
            _raise_error(reply["error"])
        return reply

    def commands(self, mesh, commands):
        """POST a batch: a reply for each command, in order (a rejected one is {"error":...}:
        the rest still ran, as PROTOCOL.md 3 says)."""
        return self._json("POST", "/api/meshes/" + self._id(mesh) + "/commands",
                          [_wire_command(c, request_id_allowed=True) for c in commands])

    def download(self, mesh, format="ply", etag=None, revision=None):
        """GET the current mesh as a file: (bytes, etag). With `etag` (an earlier answer's),
        returns (None, etag) when the mesh has not changed since (304). With `revision` (an
        int), the mesh as it was at that revision, while it is in the mesh's undo history
        (PROTOCOL.md 3); DeformdError with status 409 when it is not."""
        headers = {"If-None-Match": etag} if etag else None
        query = f"?format={format}" + ("" if revision is None else f"&revision={int(revision)}")
        status, response_headers, payload = self._request(
            "GET", f"/api/meshes/{self._id(mesh)}/mesh{query}", headers=headers)
        tag = response_headers.get("ETag") or response_headers.get("Etag")
        return (None if status == 304 else payload), tag

    def weights(self, mesh, point):
        """Control point `point`'s column of the weights W (PROTOCOL.md 3, Weights): (vertex
        ids, weights), an array of uint32 (ascending) and an array('f'), one weight (in (0, 1])
        a vertex; vertices not listed have weight 0 for the point."""
        _, _, data = self._request("GET", f"/api/meshes/{self._id(mesh)}/weights?point={int(point)}")
        if len(data) < 12 or data[:4] != b"DWGT":
            raise DeformdError("bad_frame", "weights: not a DWGT buffer")
        (count,) = struct.unpack_from("<I", data, 8)
        if len(data) != 12 + 8 * count:
            raise DeformdError("bad_frame", f"weights: {len(data)} bytes for {count} vertices")
        return _uints(data, 12, count), _floats(data, 12 + 4 * count, count)

    def positions(self, mesh):
        """The server's current positions as array('f') (x, y, z per vertex), from its PLY."""
        data, _ = self.download(mesh, "ply")
        return _parse_binary_ply_positions(data)

    def session(self, mesh, timeout=30.0):
        """A WebSocket session with `mesh` open (see Session)."""
        session = Session(self.url, token=self.token, timeout=timeout)
        try:
            session.open(mesh)
        except BaseException:
            session.close()
            raise
        return session


_TYPES = {"obj": "model/obj", "off": "model/x-off", "ply": "model/x-ply", "stl": "model/stl"}


def _wire_command(command, request_id_allowed=False):
    """`command` as protocol version 2 has it: control points named `point`. The version 1
    forms are rewritten: a move's `points[k].id` and a rotate's or scale's `id` (without
    `point` or `points`) become `point`. Otherwise `id` is a request id: refused unless
    allowed."""
    if not isinstance(command, dict):
        return command
    out = dict(command)
    op = out.get("op")
    if op == "move" and isinstance(out.get("points"), list):
        out["points"] = [
            {("point" if k == "id" and "point" not in p else k): v for k, v in p.items()}
            if isinstance(p, dict) else p for p in out["points"]]
    if op in ("rotate", "scale") and "point" not in out and "points" not in out and "id" in out:
        out["point"] = out.pop("id")
    if "id" in out and not request_id_allowed:
        raise ValueError("the request id is the session's: leave out \"id\"")
    return out


# ---------------------------------------------------------------- WebSocket


class Session:
    """One WebSocket connection (RFC 6455, no extensions) speaking protocol version 2: it says
    hello (`hello` holds the reply: session, role, limits) before anything else. After
    open(mesh) it holds the mesh's `positions` (array('f')), `triangles` (array of uint32),
    `revision` and `metadata` (control_points named by `point`), and applies every frame it
    reads. Text messages are told apart by "type": "reply" and "error" answer the request sent
    (one at a time), pushes ("update", "state", "mesh_state", and "metadata" after open) are
    kept in `texts`; an update's "commands" are the commands it applied, as the command log
    writes them. Not thread-safe."""

    _GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"

    def __init__(self, url="http://127.0.0.1:8080", token=None, timeout=30.0):
        parts = urllib.parse.urlsplit(url)
        secure = parts.scheme in ("https", "wss")
        host = parts.hostname or "127.0.0.1"
        port = parts.port or (443 if secure else 80)
        self.timeout = timeout
        self.mesh = None
        self.metadata = None
        self.positions = None
        self.triangles = None
        self.revision = None
        self.texts = []  # server messages nobody asked for (updates, states), newest last
        self._next_id = 0
        self._buffer = b""
        raw = socket.create_connection((host, port), timeout=timeout)
        raw.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = ssl.create_default_context().wrap_socket(raw, server_hostname=host) \
            if secure else raw
        key = base64.b64encode(os.urandom(16)).decode()
        lines = [f"GET /ws HTTP/1.1", f"Host: {host}:{port}", "Upgrade: websocket",
                 "Connection: Upgrade", f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13",
                 "User-Agent: deformd-python"]
        if token:
            lines.append("Authorization: Bearer " + token)
        self._sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        head = self._read_until(b"\r\n\r\n")
        status = head.split(b"\r\n", 1)[0]
        if b" 101 " not in status + b" ":
            body = self._buffer
            try:
                _raise_error(json.loads(body).get("error"), int(status.split()[1]))
            except (ValueError, AttributeError, IndexError):
                raise ConnectionClosed(f"upgrade refused: {status.decode(errors='replace')}")
        expected = base64.b64encode(hashlib.sha1((key + self._GUID).encode()).digest())
        accept = [line.split(b":", 1)[1].strip() for line in head.split(b"\r\n")[1:]
                  if line.lower().startswith(b"sec-websocket-accept:")]
        if accept != [expected]:
            raise ConnectionClosed("upgrade: wrong Sec-WebSocket-Accept")
        self.hello = None
        try:
            self.hello = self.request({"op": "hello", "version": PROTOCOL_VERSION})
        except BaseException:
            self.close()
            raise
        if self.hello.get("version") != PROTOCOL_VERSION:
            self.close()
            raise DeformdError("bad_version", f"the server answered hello version "
                               f"{self.hello.get('version')!r}, not {PROTOCOL_VERSION}")

    # -- context manager
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        try:
            self._send_frame(0x8, struct.pack(">H", 1000))
        except OSError:
            pass
        try:
            self._sock.close()
        except OSError:
            pass

    # -- transport
    def _recv(self, n):
        if len(self._buffer) < n:
            parts = [self._buffer]
            have = len(self._buffer)
            while have < n:
                chunk = self._sock.recv(max(n - have, 65536))
                if not chunk:
                    raise ConnectionClosed("the server closed the connection")
                parts.append(chunk)
                have += len(chunk)
            self._buffer = b"".join(parts)
        data, self._buffer = self._buffer[:n], self._buffer[n:]
        return data

    def _read_until(self, marker):
        while marker not in self._buffer:
            chunk = self._sock.recv(65536)
            if not chunk:
                raise ConnectionClosed("the server closed the connection")
            self._buffer += chunk
            if len(self._buffer) > 65536:
                raise ConnectionClosed("upgrade answer over 64 KiB")
        head, self._buffer = self._buffer.split(marker, 1)
        return head

    def _send_frame(self, opcode, payload):
        mask = os.urandom(4)
        n = len(payload)
        if n < 126:
            header = struct.pack(">BB", 0x80 | opcode, 0x80 | n)
        elif n < 65536:
            header = struct.pack(">BBH", 0x80 | opcode, 0x80 | 126, n)
        else:
            header = struct.pack(">BBQ", 0x80 | opcode, 0x80 | 127, n)
        key = (mask * (n // 4 + 1))[:n]
        masked = (int.from_bytes(payload, "little") ^ int.from_bytes(key, "little")).to_bytes(
            n, "little")
        self._sock.sendall(header + mask + masked)

    def send(self, message):
        """Sends one JSON message (a dict) as a text frame."""
        self._send_frame(0x1, json.dumps(message).encode())

    def receive(self, timeout=None):
        """The next message: ("text", dict) or ("binary", Frame), the frame already applied to
        the vertex buffer. Answers pings; raises ConnectionClosed on a close frame."""
        self._sock.settimeout(self.timeout if timeout is None else timeout)
        message, kind = b"", None
        while True:
            b0, b1 = self._recv(2)
            opcode, fin, n = b0 & 0x0F, b0 & 0x80, b1 & 0x7F
            if b1 & 0x80:
                raise ConnectionClosed("a masked frame from the server")
            if n == 126:
                n = struct.unpack(">H", self._recv(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._recv(8))[0]
            if n > 1 << 31:
                raise ConnectionClosed(f"a frame of {n} bytes")
            payload = self._recv(n)
            if opcode == 0x8:
                code = struct.unpack(">H", payload[:2])[0] if len(payload) >= 2 else 1005
                raise ConnectionClosed(f"closed by the server ({code} "
                                       f"{payload[2:].decode(errors='replace')})")
            if opcode == 0x9:
                self._send_frame(0xA, payload)
                continue
            if opcode == 0xA:
                continue
            if opcode in (0x1, 0x2):
                kind, message = opcode, payload
            elif opcode == 0x0 and kind is not None:
                message += payload
            else:
                raise ConnectionClosed(f"unexpected opcode {opcode}")
            if fin:
                break
        if kind == 0x1:
            return "text", json.loads(message)
        frame = decode_frame(message)
        self._apply(frame)
        return "binary", frame

    def _apply(self, frame):
        if self.mesh is not None and frame.mesh != self.mesh:
            return  # a frame of a mesh closed meanwhile
        if frame.type == TRIANGLES:
            self.triangles = frame.indices
        elif frame.type == POSITIONS:
            self.positions = frame.positions
            self.revision = frame.revision
        else:
            if self.positions is None or frame.base_revision != self.revision:
                raise FrameError(f"DELTA from revision {frame.base_revision}, the buffer is at "
                                 f"{self.revision}")
            if frame.vertex_count * 3 != len(self.positions):
                raise FrameError("DELTA: another vertex count")
            for k, i in enumerate(frame.ids):
                self.positions[3 * i:3 * i + 3] = frame.positions[3 * k:3 * k + 3]
            self.revision = frame.revision

    def request(self, message):
        """Sends `message` as it is, with a fresh request id, and returns its reply (the
        {"type": "reply", ...} message); frames read meanwhile are applied and pushes kept in
        `texts`. Raises the error answer's error (a "type": "error" message with this request's
        id, or none when the server could not read it)."""
        self._next_id += 1
        request_id = f"py-{self._next_id}"
        self.send(dict(message, id=request_id))
        while True:
            kind, value = self.receive()
            if kind != "text":
                continue
            kind = value.get("type")
            if kind == "reply" and value.get("id") == request_id:
                return value
            if kind == "error" and value.get("id") in (request_id, None):
                _raise_error(value.get("error"))
            if kind not in ("reply", "error"):
                self._keep(value)
            # else: an answer to no request of ours (one at a time): dropped

    def _keep(self, message):
        if message.get("type") == "metadata" and self.mesh is not None \
                and message.get("mesh") == self.mesh:
            self.metadata = message
        self.texts.append(message)
        del self.texts[:-1000]

    def open(self, mesh):
        """Opens `mesh` and reads until its METADATA, TRIANGLES and POSITIONS are here."""
        self.mesh = mesh
        self.metadata = None
        reply = self.request({"op": "open", "mesh": mesh})
        while reply.get("state") == "precomputing" or self.metadata is None:
            kind, value = self.receive(timeout=max(self.timeout, 120))
            if kind == "text" and value.get("type") == "metadata":
                self.metadata = value
            elif kind == "text" and value.get("type") == "mesh_state":
                if value.get("state") in ("failed", "deleted"):
                    _raise_error(value.get("error", {"code": value["state"], "message": mesh}))
                if value.get("state") == "ready":
                    reply = dict(reply, state="ready")
        while self.triangles is None or self.positions is None:
            self.receive()
        return reply

    def command(self, command):
        """One edit command (PROTOCOL.md 1.2): its reply (with the revision that includes it;
        its poses name their control point `point`). Control points are `point`:
        {"op": "move", "points": [{"point": 3, "to": [x, y, z]}]},
        {"op": "rotate", "point": 3, "axis": [0, 0, 1], "angle": 0.5}. The version 1 forms (a
        move's points[k]["id"], a rotate's or scale's "id") are rewritten to `point`; any other
        "id" is refused: the request id is the session's."""
        return self.request(_wire_command(command))

    def wait_revision(self, revision, timeout=None):
        """Reads until the vertex buffer is at `revision` or later."""
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while self.revision is None or self.revision < revision:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"revision {revision} not reached (at {self.revision})")
            kind, value = self.receive(timeout=left)
            if kind == "text" and value.get("type") not in ("reply", "error"):
                self._keep(value)
        return self.revision
