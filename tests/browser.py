"""Headless Chromium driven over the DevTools protocol, with the Python standard library only.

``Browser`` starts Debian's ``chromium`` (``CHROMIUM`` environment variable or
``/usr/bin/chromium``) headless with a fresh profile and ``--remote-debugging-port=0``, reads the
port from ``DevToolsActivePort``, opens a page target and talks to it through a minimal
WebSocket client (RFC 6455: masked client text frames, unmasked server frames). It collects
console messages, uncaught exceptions and log entries, so that a test can fail on any error.

    with Browser() as browser:
        browser.open(Path("index.html"))
        browser.evaluate("1 + 1")           # -> 2
        png = browser.screenshot()          # bytes of a PNG
        assert not browser.errors()
"""

from __future__ import annotations

import base64
import http.client
import json
import os
import shutil
import socket
import struct
import subprocess
import tempfile
import time
from pathlib import Path

CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")

FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    # WebGL without a GPU: the software (SwiftShader) path, which recent Chromium only enables
    # on request.
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--hide-scrollbars", "--mute-audio",
)


def chromium_available() -> bool:
    return Path(CHROMIUM).exists() or shutil.which(CHROMIUM) is not None


class WebSocket:
    """Just enough of RFC 6455 for the DevTools protocol on localhost."""

    def __init__(self, url: str, timeout: float = 30.0):
        assert url.startswith("ws://"), url
        host_port, _, path = url[len("ws://"):].partition("/")
        host, _, port = host_port.partition(":")
        self.sock = socket.create_connection((host, int(port)), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        request = (f"GET /{path} HTTP/1.1\r\nHost: {host_port}\r\nUpgrade: websocket\r\n"
                   f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                   "Sec-WebSocket-Version: 13\r\n\r\n")
        self.sock.sendall(request.encode())
        response = b""
        while b"\r\n\r\n" not in response:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("DevTools closed the connection during the handshake")
            response += chunk
        head, _, self._buffer = response.partition(b"\r\n\r\n")
        if b" 101 " not in head.split(b"\r\n")[0]:
            raise ConnectionError(f"WebSocket handshake refused: {head[:200]!r}")

    def _read(self, n: int) -> bytes:
        while len(self._buffer) < n:
            chunk = self.sock.recv(max(65536, n - len(self._buffer)))
            if not chunk:
                raise ConnectionError("DevTools closed the connection")
            self._buffer += chunk
        data, self._buffer = self._buffer[:n], self._buffer[n:]
        return data

    def send(self, text: str) -> None:
        payload = text.encode()
        header = bytearray([0x81])  # FIN + text
        n = len(payload)
        if n < 126:
            header.append(0x80 | n)
        elif n < 1 << 16:
            header += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            header += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(bytes(header) + mask + masked)

    def receive(self) -> str:
        message = b""
        while True:
            b0, b1 = self._read(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._read(8))[0]
            payload = self._read(n)
            opcode = b0 & 0x0F
            if opcode == 0x8:
                raise ConnectionError("DevTools closed the WebSocket")
            if opcode in (0x9, 0xA):  # ping/pong: not used by DevTools
                continue
            message += payload
            if b0 & 0x80:
                return message.decode()

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


class Browser:
    """One headless Chromium with one page (module docstring)."""

    def __init__(self, width: int = 1000, height: int = 750, timeout: float = 60.0):
        self.width, self.height, self.timeout = width, height, timeout
        self.console: list[dict] = []  # {"level", "text"} of every console/log message
        self.exceptions: list[str] = []
        self.contexts: list[dict] = []  # JavaScript execution contexts (one per frame and world)
        self._id = 0

    def __enter__(self) -> "Browser":
        self._profile = tempfile.mkdtemp(prefix="qfb-chromium-")
        self.process = subprocess.Popen(
            [CHROMIUM, *FLAGS, f"--user-data-dir={self._profile}", "--remote-debugging-port=0",
             f"--window-size={self.width},{self.height}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = Path(self._profile) / "DevToolsActivePort"
        deadline = time.monotonic() + self.timeout
        while not (port_file.exists() and port_file.read_text().strip()):
            if self.process.poll() is not None or time.monotonic() > deadline:
                self.__exit__(None, None, None)
                raise RuntimeError("chromium did not open its DevTools port")
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        connection = http.client.HTTPConnection("127.0.0.1", port, timeout=self.timeout)
        connection.request("GET", "/json/list")
        pages = [t for t in json.loads(connection.getresponse().read()) if t["type"] == "page"]
        self.ws = WebSocket(pages[0]["webSocketDebuggerUrl"], self.timeout)
        for domain in ("Page", "Runtime", "Log"):
            self.call(f"{domain}.enable")
        self.call("Emulation.setDeviceMetricsOverride", width=self.width, height=self.height,
                  deviceScaleFactor=1, mobile=False)
        return self

    def __exit__(self, *exc) -> None:
        ws = getattr(self, "ws", None)
        if ws is not None:
            ws.close()
        self.process.terminate()
        try:
            self.process.wait(10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        shutil.rmtree(self._profile, ignore_errors=True)

    # ------------------------------------------------------------------ protocol

    def _event(self, message: dict) -> None:
        method, params = message.get("method"), message.get("params", {})
        if method == "Runtime.consoleAPICalled":
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in params["args"])
            self.console.append({"level": params["type"], "text": text})
        elif method == "Runtime.exceptionThrown":
            details = params["exceptionDetails"]
            self.exceptions.append(details.get("exception", {}).get("description", details["text"]))
        elif method == "Runtime.executionContextCreated":
            self.contexts.append(params["context"])
        elif method == "Runtime.executionContextsCleared":
            self.contexts = []
        elif method == "Log.entryAdded":
            entry = params["entry"]
            self.console.append({"level": entry["level"], "text": f"{entry.get('url', '')}: {entry['text']}"})
        self._events.append(message)

    def call(self, method: str, **params):
        """Send one DevTools command and return its result (events seen meanwhile are kept)."""
        self._id += 1
        self._events = getattr(self, "_events", [])
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.receive())
            if message.get("id") == self._id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            self._event(message)

    def wait_for_event(self, method: str, timeout: float | None = None) -> dict:
        deadline = time.monotonic() + (timeout or self.timeout)
        for message in getattr(self, "_events", []):
            if message.get("method") == method:
                return message
        self.ws.sock.settimeout(timeout or self.timeout)
        while time.monotonic() < deadline:
            message = json.loads(self.ws.receive())
            self._event(message)
            if message.get("method") == method:
                return message
        raise TimeoutError(method)

    # ------------------------------------------------------------------ page

    def open(self, path) -> None:
        """Load a local file (a Path) or a URL (a str starting with http://) and wait for its
        load event."""
        self._events = []
        self.contexts = []
        url = path if isinstance(path, str) and path.startswith("http") else Path(path).resolve().as_uri()
        self.call("Page.navigate", url=url)
        self.wait_for_event("Page.loadEventFired")

    def frame_context(self, timeout: float = 30.0) -> int:
        """The id of the JavaScript context of the page's (first) iframe, once it exists."""
        main = self.call("Page.getFrameTree")["frameTree"]["frame"]["id"]
        deadline = time.monotonic() + timeout
        while True:
            self.evaluate("0")  # lets pending events in
            for c in self.contexts:
                aux = c.get("auxData", {})
                if aux.get("isDefault") and aux.get("frameId") != main:
                    return c["id"]
            if time.monotonic() > deadline:
                raise TimeoutError("no iframe context")
            time.sleep(0.1)

    def evaluate(self, expression: str, await_promise: bool = False, context: int | None = None):
        """The value of a JavaScript expression in the page, or in the execution context
        ``context`` (see :meth:`frame_context`); exceptions raise RuntimeError."""
        extra = {} if context is None else {"contextId": context}
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                           awaitPromise=await_promise, **extra)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression!r}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait_until(self, expression: str, timeout: float = 30.0, context: int | None = None) -> None:
        """Poll a JavaScript condition until it is true."""
        deadline = time.monotonic() + timeout
        while not self.evaluate(expression, context=context):
            if time.monotonic() > deadline:
                raise TimeoutError(expression)
            time.sleep(0.1)

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def errors(self) -> list[str]:
        """Every console error and uncaught exception seen so far."""
        return self.exceptions + [m["text"] for m in self.console if m["level"] == "error"]


def decode_png(data: bytes):
    """An (H, W, 3) uint8 array of a PNG (Pillow)."""
    import io

    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def meshcat_commands(html: str) -> list[dict]:
    """The meshcat commands a ``Meshcat.StaticHtml()`` page carries (base64 msgpack, decoded)."""
    import re

    import msgpack

    return [msgpack.unpackb(base64.b64decode(c), raw=False, strict_map_key=False)
            for c in re.findall(r'fetch\("data:application/octet-binary;base64,([^"]*)"\)', html)]


def animation_tracks(html: str) -> tuple[float, dict[str, dict[str, list]]]:
    """(frames per second, {path: {track name ('.position', '.scale', ...): [(frame, value)]}})
    of the page's recorded animation."""
    fps, tracks = None, {}
    for command in meshcat_commands(html):
        if command["type"] != "set_animation":
            continue
        for animation in command["animations"]:
            clip = animation["clip"]
            fps = clip["fps"]
            tracks[animation["path"]] = {
                t["name"]: [(k["time"], k["value"]) for k in t["keys"]] for t in clip["tracks"]}
    return fps, tracks
