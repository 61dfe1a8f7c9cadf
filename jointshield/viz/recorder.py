"""A meshcat window that records the scene in memory, for the static HTML export."""

from __future__ import annotations

import base64
import gzip
import json
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import ConfigurationError

__all__ = ["SceneRecorder", "has_object"]


class SceneRecorder:
    """A meshcat window that keeps the scene in memory instead of sending it to a server.

    It holds the scene like meshcat's server does (one object, transform and property list per
    path, later commands replacing earlier ones) and builds the static HTML in
    :meth:`get_scene`, which is what ``meshcat.Visualizer.static_html()`` calls, by handing
    meshcat's viewer script and the encoded scene to ``page``. No process is started and no
    socket is opened.

    Parameters
    ----------
    page:
        Called with the keywords ``title`` (HTML-escaped), ``viewer_js``, ``data`` (JSON),
        ``scene`` and ``animation`` (base64); returns the HTML page.
    """

    def __init__(self, page: Callable[..., str]) -> None:
        from meshcat.servers.tree import SceneTree

        self.page = page
        self.tree = SceneTree()
        self.animation: bytes | None = None
        self.clones: list[tuple[list[str], list[str]]] = []
        self.data: dict[str, Any] = {}
        self.title = "jointshield"
        self.compress = True
        self.web_url = ""

    def send(self, command: Any) -> None:
        import umsgpack
        from meshcat.servers.tree import find_node

        data = command.lower()
        kind = data["type"]
        path = [p for p in str(data.get("path", "")).split("/") if p]
        packed = umsgpack.packb(data)
        if kind == "set_animation":
            self.animation = packed
        elif kind == "set_object":
            node = find_node(self.tree, path)
            node.object = packed
            node.properties = []
        elif kind == "set_transform":
            find_node(self.tree, path).transform = packed
        elif kind == "set_property":
            find_node(self.tree, path).properties.append(packed)
        elif kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                from meshcat.servers.tree import SceneTree

                self.tree = SceneTree()
        else:
            raise ConfigurationError(f"meshcat command {kind!r} cannot be exported to static HTML")

    def get_image(self) -> None:  # pinocchio checks that the viewer can take images
        raise ConfigurationError("a static HTML export cannot capture images; open the HTML in a browser")

    def _stream(self) -> bytes:
        from meshcat.servers.tree import walk

        blobs: list[bytes] = []
        for node in walk(self.tree):
            if node.object is not None:
                blobs.append(node.object)
            blobs.extend(node.properties)
            if node.transform is not None:
                blobs.append(node.transform)
        out = bytearray()
        for b in blobs:
            out += struct.pack("<I", len(b)) + b
        return bytes(out)

    def get_scene(self) -> str:
        import meshcat

        viewer_js = (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text(encoding="utf-8")
        stream = self._stream()
        anim = self.animation or b""
        if self.compress:
            stream, anim = gzip.compress(stream, 6), gzip.compress(anim, 6)
        data = dict(self.data, clones=self.clones, compressed=self.compress)
        data_json = json.dumps(data, separators=(",", ":")).replace("<", "\\u003c")
        title = self.title.replace("&", "&amp;").replace("<", "&lt;")
        return self.page(
            title=title,
            viewer_js=viewer_js,
            data=data_json,
            scene=base64.b64encode(stream).decode("ascii"),
            animation=base64.b64encode(anim).decode("ascii"),
        )


def has_object(window: SceneRecorder, path: list[str]) -> bool:
    """Whether the recorded scene has an object at ``path``."""
    from meshcat.servers.tree import find_node

    return find_node(window.tree, path).object is not None
