"""A stand-in for a browser on arm_view's page: the websocket, without the drawing.

viser counts a browser as connected once its first camera message arrives; this client sends
one, as the page does on load, then takes the scene stream in a thread and counts it. The
tests use it where a real browser is not the point, and the bench uses it for "the view open"
(a browser's rendering would run on its own machine's GPU, not on the loop's cores).
"""
import socket
import threading


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now, for an arm_view to serve on."""
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


class ViewerClient:
    """A connected viewer of the scene served on ``127.0.0.1:port``.

    Attributes:
        messages, bytes: what it has received so far.
    """

    def __init__(self, port: int):
        import msgspec
        import viser
        from viser._messages import ViewerCameraMessage   # the page's own first message
        from websockets.sync.client import connect

        self.messages, self.bytes = 0, 0
        self._socket = connect(f'ws://127.0.0.1:{port}', max_size=None, open_timeout=30,
                               subprotocols=[f'viser-v{viser.__version__}'])
        camera = ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(2.0, -2.0, 1.0), fov=1.3, near=0.01,
            far=100.0, image_height=600, image_width=800, look_at=(0.0, 0.0, 0.5),
            up_direction=(0.0, 0.0, 1.0))
        self._socket.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
        self._thread = threading.Thread(target=self._take, daemon=True)
        self._thread.start()

    def _take(self) -> None:
        try:
            for message in self._socket:
                self.messages += 1
                self.bytes += len(message)
        except Exception:  # closed under it: nothing left to count
            pass

    def close(self) -> None:
        """Disconnect."""
        self._socket.close()
        self._thread.join(timeout=5)

    def __enter__(self):
        return self

    def __exit__(self, *_):
        self.close()
