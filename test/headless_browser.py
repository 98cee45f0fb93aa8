"""Headless Chromium driven over its DevTools protocol (a websocket), for the browser tests.

Debian's ``chromium`` package, never a downloaded browser; the protocol is spoken with the
``websockets`` library viser already brings. Only what the tests need: open a page, evaluate
an expression, take a screenshot.
"""
import base64
import io
import itertools
import json
import os
import re
import shutil
import subprocess
import tempfile
import threading
import time
import urllib.request

CHROMIUM = shutil.which('chromium') or shutil.which('chromium-browser')
#: Flags that work on a machine with no display, no GPU and no network beyond loopback.
FLAGS = ('--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
         '--disable-background-networking', '--disable-component-update', '--disable-sync',
         '--hide-scrollbars', '--mute-audio')
START_TIMEOUT_S = 60.0


class HeadlessChromium:
    """One headless Chromium with one page, in a fresh profile, removed on close."""

    def __init__(self, width: int = 800, height: int = 600):
        from websockets.sync.client import connect

        self.width, self.height = width, height
        self._profile = tempfile.mkdtemp(prefix='trajectory_ik-chromium-')
        self._process = subprocess.Popen(
            [CHROMIUM, *FLAGS, f'--user-data-dir={self._profile}', '--remote-debugging-port=0',
             f'--window-size={width},{height}', 'about:blank'],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            text=True)
        self.log = []
        port = self._read_port()
        threading.Thread(target=self._drain, daemon=True).start()
        self._ids = itertools.count(1)
        self._socket = connect(self._page_socket(port), max_size=None, open_timeout=30)
        self.call('Emulation.setDeviceMetricsOverride', width=width, height=height,
                  deviceScaleFactor=1, mobile=False)

    def _read_port(self) -> int:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            line = self._process.stderr.readline()
            if not line and self._process.poll() is not None:
                break
            self.log.append(line)
            match = re.search(r'DevTools listening on ws://[^:]+:(\d+)/', line)
            if match:
                return int(match.group(1))
        self.close()
        raise RuntimeError('chromium did not start:\n' + ''.join(self.log[-20:]))

    def _drain(self) -> None:
        for line in self._process.stderr:
            self.log.append(line)

    @staticmethod
    def _page_socket(port: int) -> str:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            with urllib.request.urlopen(f'http://127.0.0.1:{port}/json/list', timeout=10) as r:
                pages = [t for t in json.load(r) if t.get('type') == 'page']
            if pages or time.monotonic() > deadline:
                return pages[0]['webSocketDebuggerUrl']
            time.sleep(0.1)

    def call(self, method: str, **params) -> dict:
        """Send one DevTools command and return its result (events meanwhile are skipped)."""
        number = next(self._ids)
        self._socket.send(json.dumps({'id': number, 'method': method, 'params': params}))
        while True:
            reply = json.loads(self._socket.recv(timeout=60))
            if reply.get('id') == number:
                if 'error' in reply:
                    raise RuntimeError(f'{method}: {reply["error"]}')
                return reply.get('result', {})

    def open(self, url: str, timeout_s: float = 60.0) -> None:
        """Load ``url`` and wait until the document has loaded."""
        self.call('Page.navigate', url=url)
        deadline = time.monotonic() + timeout_s
        while self.evaluate('document.readyState') != 'complete':
            if time.monotonic() > deadline:
                raise AssertionError(f'{url} did not load within {timeout_s} s')
            time.sleep(0.1)

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page."""
        result = self.call('Runtime.evaluate', expression=expression, returnByValue=True)
        return result.get('result', {}).get('value')

    def screenshot(self):
        """The page as it is now, as a PIL RGB image."""
        from PIL import Image

        data = self.call('Page.captureScreenshot', format='png')['data']
        return Image.open(io.BytesIO(base64.b64decode(data))).convert('RGB')

    def close(self) -> None:
        """Quit the browser and remove its profile."""
        socket = getattr(self, '_socket', None)
        if socket is not None:
            socket.close()
        if self._process.poll() is None:
            self._process.terminate()
            try:
                self._process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *_):
        self.close()


def available() -> bool:
    """Whether a Chromium is installed to test with."""
    return CHROMIUM is not None and os.access(CHROMIUM, os.X_OK)
