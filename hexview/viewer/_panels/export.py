"""Export panel: a PNG of the current view, and the workspace cloud (PLY, CSV) and boundary
mesh (GLB) written into a folder the user chooses; the saved path is shown."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import viser

if TYPE_CHECKING:
    from hexview.viewer._app import HexapodViewer

__all__ = ["ExportPanel", "flatten_rgba"]


def flatten_rgba(img: np.ndarray, background: tuple[int, int, int] = (255, 255, 255)) -> np.ndarray:
    """Composite an (H, W, 4) render over an opaque background → (H, W, 3) uint8.

    viser's PNG renders have a transparent background; flattened, the file looks like the
    browser view in every image viewer.
    """
    if img.ndim == 3 and img.shape[2] == 3:
        return img.astype(np.uint8)
    rgb = img[..., :3].astype(float)
    a = img[..., 3:4].astype(float) / 255.0
    out = rgb * a + np.asarray(background, dtype=float) * (1.0 - a)
    return np.rint(out).astype(np.uint8)


class ExportPanel:
    """Buttons that save into :attr:`folder` (created on first use)."""

    def __init__(self, app: HexapodViewer) -> None:
        self.app = app
        self._counter = 0
        gui = app.server.gui
        with gui.add_folder("Screenshot & export"):
            self.folder = gui.add_text("output folder", initial_value=str(app.out_dir),
                                       hint="folder on the server machine; created if missing")
            self.screenshot = gui.add_button("Save screenshot (PNG)",
                                             hint="renders the view of the tab you click in")
            self.cloud_ply = gui.add_button("Export cloud (PLY)")
            self.cloud_csv = gui.add_button("Export cloud (CSV)")
            self.mesh_glb = gui.add_button("Export boundary mesh (GLB)")
            self.message = gui.add_markdown("")
        self.screenshot.on_click(self._on_screenshot)
        self.cloud_ply.on_click(lambda e: self._on_cloud(e, "ply"))
        self.cloud_csv.on_click(lambda e: self._on_cloud(e, "csv"))
        self.mesh_glb.on_click(self._on_mesh)

    # -- helpers -------------------------------------------------------------------------------
    def _path(self, stem: str, suffix: str) -> Path:
        folder = Path(self.folder.value.strip() or ".").expanduser()
        folder.mkdir(parents=True, exist_ok=True)
        self._counter += 1
        stamp = time.strftime("%Y%m%d-%H%M%S")
        return (folder / f"hexview-{stem}-{stamp}-{self._counter:03d}.{suffix}").resolve()

    def _done(self, path: Path) -> None:
        self.app.saved.append(str(path))
        self.message.content = f"saved `{path}`"
        self.app.write_state()

    def _fail(self, text: str, event: viser.GuiEvent | None) -> None:
        self.message.content = f"**error:** {text}"
        if event is not None and event.client is not None:
            event.client.add_notification("Not saved", text, color="red",
                                          auto_close_seconds=8.0)

    @staticmethod
    def _client(event: viser.GuiEvent | None, server: viser.ViserServer) -> viser.ClientHandle:
        if event is not None and event.client is not None:
            return event.client
        clients = list(server.get_clients().values())
        if not clients:
            raise RuntimeError("no browser tab is connected; a screenshot needs one to render")
        return clients[0]

    # -- actions (also callable from Python: event=None) ---------------------------------------
    def save_screenshot(self, event: viser.GuiEvent | None = None,
                        timeout: float = 30.0) -> Path | None:
        """Render the clicking tab's view (or the first tab's) with ``get_render`` → PNG."""
        from PIL import Image

        try:
            client = self._client(event, self.app.server)
            cam = client.camera
            # get_render must not exceed the browser's canvas; fall back to 720p if unknown.
            w = int(cam.image_width) or 1280
            h = int(cam.image_height) or 720
            img = client.get_render(height=h, width=w, transport_format="png", timeout=timeout)
            path = self._path("view", "png")
            Image.fromarray(flatten_rgba(np.asarray(img))).save(path)
        except Exception as exc:  # a GUI action: report, don't kill the callback thread
            self._fail(f"screenshot failed: {exc}", event)
            return None
        self._done(path)
        return path

    def export_cloud(self, fmt: str, event: viser.GuiEvent | None = None) -> Path | None:
        """Write the current workspace cloud (mm, pose-translation coordinates) as PLY/CSV."""
        ws = self.app.panels.get("WorkspacePanel")
        cloud = getattr(ws, "cloud", None)
        if cloud is None:
            self._fail("no workspace cloud yet (is 'show cloud' on?)", event)
            return None
        try:
            from hexview.export import colors_from_values, export_cloud

            path = self._path("cloud", fmt)
            export_cloud(path, cloud.points, values=cloud.values,
                         colors=colors_from_values(cloud.values))
        except Exception as exc:
            self._fail(f"cloud export failed: {exc}", event)
            return None
        self._done(path)
        return path

    def export_mesh(self, event: viser.GuiEvent | None = None) -> Path | None:
        """Write the boundary mesh (mm, pose-translation coordinates) as GLB; computes it if
        the boundary toggle was off."""
        ws = self.app.panels.get("WorkspacePanel")
        if ws is None or getattr(ws, "_ws", None) is None:
            self._fail("the workspace module is not available", event)
            return None
        try:
            from hexview.export import export_mesh

            mesh = ws.mesh if ws._mesh_key == self._mesh_key() else None
            if mesh is None:
                from hexview.viewer._panels.workspace import BOUNDARY_STEP

                snap = self.app.state.snapshot()
                mesh = ws._ws.boundary_mesh(snap.geometry, tuple(snap.pose[3:]),
                                            step=BOUNDARY_STEP)
            path = self._path("boundary", "glb")
            export_mesh(path, mesh)
        except Exception as exc:
            self._fail(f"mesh export failed: {exc}", event)
            return None
        self._done(path)
        return path

    def _mesh_key(self) -> tuple:
        snap = self.app.state.snapshot()
        return (snap.geometry_version, tuple(float(v) for v in snap.pose[3:]))

    def _on_screenshot(self, event: viser.GuiEvent) -> None:
        self.message.content = "rendering…"
        self.save_screenshot(event)

    def _on_cloud(self, event: viser.GuiEvent, fmt: str) -> None:
        self.export_cloud(fmt, event)

    def _on_mesh(self, event: viser.GuiEvent) -> None:
        self.export_mesh(event)
