"""The viewer's Bokeh document: the map, the value image, the flow, the path and the controls.

One :class:`Viewer` per browser page (a Bokeh session). Everything that takes time (solves, flow
lines, the descent) runs on the page's :class:`~hjbplan.viewer.session.SolveQueue` worker thread;
results come back to the document through ``doc.add_next_tick_callback``, the one thread-safe
entry into a Bokeh document. The page marks its state for tests and scripts in the status line:
``data-testid`` spans ``outcome``, ``length``, ``value``, ``sigma``, ``seq`` (the request shown)
and ``error``.
"""

from __future__ import annotations

import base64
import io
import os
import re
import shutil
import socket
import tempfile
from functools import partial
from html import escape

import numpy as np

from ..paths.planned import path_csv, path_summary, summary_json
from .session import SIGMA_LADDER, Params, Result, SolveQueue, sigma_label

__all__ = ["make_app", "serve", "load_source", "Viewer"]

OBSTACLE_RGBA = (26, 26, 26, 255)     # plotting.plot_world: (0.1, 0.1, 0.1)
GOAL_RGBA = (242, 191, 26, 255)       # plotting.plot_world: (0.95, 0.75, 0.1)
UPLOAD_SUFFIXES = (".yaml", ".yml", ".map", ".png", ".pgm", ".bmp", ".tif", ".tiff", ".jpg", ".jpeg",
                   ".gif", ".npy", ".npz", ".txt")
MAX_UPLOAD_BYTES = 256 * 2**20        # per page upload (the readers' own limits apply on top)
_SPINNER = ('<span style="display:inline-block;width:0.9em;height:0.9em;border:2px solid #999;'
            'border-top-color:transparent;border-radius:50%;animation:hjbspin 0.8s linear infinite">'
            '</span><style>@keyframes hjbspin{to{transform:rotate(360deg)}}</style>')


def load_source(source):
    """``(world_or_None, obstacle, spacing, origin, map_name, goal_names)`` for a World, a map file
    path or ``"paper-maze"``. A file that marks no goal gives ``world = None`` (goals are added
    in the page). Raises :class:`~hjbplan.maps.MapError` / ``PointError`` as ``hjbplan plan`` does."""
    from ..world import World

    if isinstance(source, World):
        return source, source.obstacle, source.spacing, tuple(source.origin), "world", {}
    if str(source) == "paper-maze":
        from ..experiments.paper_maze import goal_names, paper_maze

        w = paper_maze()
        return w, w.obstacle, w.spacing, tuple(w.origin), "paper-maze", goal_names(w)
    from ..maps import read_map

    m = read_map(source, unknown="obstacle")
    try:
        w = m.to_world(None)
    except ValueError as e:
        if "goal" not in str(e) or type(e) is not ValueError:
            raise
        w = None
    return w, m.obstacle, float(m.resolution), tuple(m.origin), str(source), {}


def _rgba(obstacle, goal):
    img = np.zeros(obstacle.shape + (4,), np.uint8)
    img[obstacle] = OBSTACLE_RGBA
    img[goal] = GOAL_RGBA
    return img.view(np.uint32).reshape(obstacle.shape)


def _hex(label: str) -> str:
    from matplotlib.colors import to_hex

    from ..plotting import _label_colour

    return to_hex(_label_colour(label))


def _safe_name(name: str) -> str:
    base = os.path.basename(str(name).replace("\\", "/"))
    stem = re.sub(r"[^A-Za-z0-9._-]", "_", base).lstrip(".") or "upload"
    return stem[:100]


class Viewer:
    """The widgets and glyphs of one page, and its solve queue.

    Parameters
    ----------
    doc : bokeh.document.Document
    source : World, path or ``"paper-maze"``
    flow : bool
        Draw the flow lines of −∇J at first (a check box switches them).
    precompute : bool
        Fill the σ ladder in the background.
    start : (float, float), optional
        Initial start point in metres.
    """

    def __init__(self, doc, source, *, flow: bool = True, precompute: bool = True, start=None):
        self.doc = doc
        world, obstacle, spacing, origin, name, names = load_source(source)
        self.map_name, self.goal_names = name, names
        self.start = None if start is None else (float(start[0]), float(start[1]))
        self.current: Result | None = None
        self.seq = 0
        self._n_download = 0
        self._grid(world, obstacle, spacing, origin)
        self.queue = SolveQueue(world, self._from_worker, on_busy=self._busy_from_worker,
                                flow=True, precompute=precompute)
        self._build(flow)
        self._query_sigma()
        doc.on_session_destroyed(lambda _ctx: self.queue.close())
        doc.add_periodic_callback(self._ladder_status, 500)
        self.replan()

    def _query_sigma(self):
        """``?sigma=S`` in the page's URL sets the first σ (nearest slider stop; ``inf`` allowed)."""
        ctx = getattr(self.doc, "session_context", None)
        req = getattr(ctx, "request", None) if ctx is not None else None
        raw = (getattr(req, "arguments", None) or {}).get("sigma") if req is not None else None
        try:
            s = float(raw[0].decode()) if raw else None
        except (ValueError, UnicodeDecodeError):
            s = None
        if s is not None and s >= 0:
            from .session import _pos

            here = [abs(_pos(t) - _pos(s)) for t in SIGMA_LADDER]
            self.sigma.value = int(np.argmin(here))

    # ------------------------------------------------------------------ map state
    def _grid(self, world, obstacle, spacing, origin):
        self.world = world
        self.obstacle = np.asarray(obstacle, bool)
        self.goal = world.goal if world is not None else np.zeros_like(self.obstacle)
        self.spacing, self.origin = float(spacing), tuple(float(o) for o in origin)
        ny, nx = self.obstacle.shape
        h = 0.5 * self.spacing
        self.extent = (self.origin[0] - h, self.origin[0] + (nx - 1) * self.spacing + h,
                       self.origin[1] - h, self.origin[1] + (ny - 1) * self.spacing + h)

    def params(self) -> Params:
        planner = "harmonic" if self.planner.active == 1 else "hjb"
        return Params(planner, SIGMA_LADDER[int(self.sigma.value)], round(float(self.gamma.value), 6),
                      ("paper", "exact")[self.control.active])

    # ------------------------------------------------------------------ layout
    def _build(self, flow: bool):
        from bokeh.layouts import column, row
        from bokeh.models import (
            Button,
            CheckboxGroup,
            ColorBar,
            ColumnDataSource,
            CustomJS,
            CustomJSTickFormatter,
            Div,
            FileInput,
            LinearColorMapper,
            RadioButtonGroup,
            Range1d,
            Slider,
        )
        from bokeh.palettes import Viridis256
        from bokeh.plotting import figure

        x0, x1, y0, y1 = self.extent
        ny, nx = self.obstacle.shape
        width = 640
        height = int(min(900, max(250, width * ny / max(nx, 1)))) + 30
        p = figure(x_range=Range1d(x0, x1), y_range=Range1d(y0, y1), width=width + 90, height=height,
                   tools="pan,wheel_zoom,box_zoom,reset,save", match_aspect=True,
                   x_axis_label="x [m]", y_axis_label="y [m]", name="map")
        p.toolbar.logo = None
        self.cmap = LinearColorMapper(palette=Viridis256, low=0, high=1, nan_color=(0, 0, 0, 0))
        self.img_src = ColumnDataSource({"image": [np.full(self.obstacle.shape, np.nan, np.float32)]})
        p.image(image="image", x=x0, y=y0, dw=x1 - x0, dh=y1 - y0, source=self.img_src,
                color_mapper=self.cmap)
        self.mask_src = ColumnDataSource({"image": [_rgba(self.obstacle, self.goal)]})
        p.image_rgba(image="image", x=x0, y=y0, dw=x1 - x0, dh=y1 - y0, source=self.mask_src)
        self.flow_src = ColumnDataSource({"x": np.zeros(0, np.float32), "y": np.zeros(0, np.float32)})
        self.flow_r = p.line("x", "y", source=self.flow_src, line_color="white",
                                   line_width=0.7, line_alpha=0.8, visible=flow)
        self.path_src = ColumnDataSource({"x": [], "y": []})
        self.path_r = p.line("x", "y", source=self.path_src, line_width=3, line_color="black")
        self.start_src = ColumnDataSource({"x": [], "y": []})
        p.scatter("x", "y", source=self.start_src, size=11, marker="circle", fill_color="white",
                  line_color="black", line_width=2)
        p.add_layout(ColorBar(color_mapper=self.cmap, title="J", width=14), "right")
        p.on_event("tap", self._tap)
        self.fig = p

        labels = [sigma_label(s) for s in SIGMA_LADDER]
        self.planner = RadioButtonGroup(labels=["σ family", "harmonic"], active=0, name="planner")
        sigma_fmt = CustomJSTickFormatter(args={"labels": labels}, code="return labels[tick]")
        self.sigma = Slider(start=0, end=len(SIGMA_LADDER) - 1, step=1, value=0, title="σ (log scale)",
                            name="sigma", css_classes=["hjb-sigma"], format=sigma_fmt)
        self.gamma = Slider(start=0.5, end=1.0, step=0.01, value=0.95, title="γ", name="gamma")
        self.control = RadioButtonGroup(labels=["paper", "exact"], active=0, name="control")
        self.mode = RadioButtonGroup(labels=["set start", "add goal", "remove goal"], active=0,
                                     name="mode")
        self.flow_box = CheckboxGroup(labels=["flow lines of −∇J"], active=[0] if flow else [],
                                      name="flow")
        self.busy = Div(text="", name="busy", min_height=22)
        self.status = Div(text="", name="status", width=330)
        self.error = Div(text="", name="error", width=330)
        self.ladder = Div(text="", name="ladder")
        csv_b = Button(label="path CSV", name="export-csv", width=100)
        json_b = Button(label="summary JSON", name="export-json", width=110)
        png_b = Button(label="picture PNG", name="export-png", width=100)
        self.upload = FileInput(multiple=True, accept=",".join(UPLOAD_SUFFIXES), name="upload")
        self.download = ColumnDataSource({"name": [], "mime": [], "b64": [], "n": []})
        self.download.js_on_change("data", CustomJS(args={"src": self.download}, code="""
            const d = src.data; if (!d.name.length) return;
            const bin = atob(d.b64[0]); const buf = new Uint8Array(bin.length);
            for (let i = 0; i < bin.length; i++) buf[i] = bin.charCodeAt(i);
            const url = URL.createObjectURL(new Blob([buf], {type: d.mime[0]}));
            const a = document.createElement('a'); a.href = url; a.download = d.name[0];
            document.body.appendChild(a); a.click(); a.remove();
            setTimeout(() => URL.revokeObjectURL(url), 10000);"""))

        for w in (self.planner, self.control):
            w.on_change("active", lambda _a, _o, _n: self.replan())
        self.sigma.on_change("value", lambda _a, _o, _n: self.replan())
        self.gamma.on_change("value_throttled", lambda _a, _o, _n: self.replan())
        self.flow_box.on_change("active", lambda _a, _o, n: setattr(self.flow_r, "visible", bool(n)))
        csv_b.on_click(partial(self._export, "csv"))
        json_b.on_click(partial(self._export, "json"))
        png_b.on_click(partial(self._export, "png"))
        self.upload.on_change("value", lambda _a, _o, _n: self.doc.add_next_tick_callback(self._upload))

        title = Div(text=f"<b>hjbplan viewer</b> — {escape(self.map_name)}", name="title")
        controls = column(title, Div(text="planner"), self.planner, self.sigma, self.gamma,
                          Div(text="control rule"), self.control, Div(text="click sets"), self.mode,
                          self.flow_box, self.busy, self.status, self.error,
                          row(csv_b, json_b, png_b), Div(text="load a map (its image too for .yaml)"),
                          self.upload, self.ladder, width=340)
        self.doc.add_root(row(controls, p))
        self.doc.add_root(self.download)      # not in the layout: a root, so that it reaches the page
        self.doc.title = f"hjbplan view {self.map_name}"

    # ------------------------------------------------------------------ requests and results
    def replan(self):
        """Ask the worker for the current parameters and start (supersedes earlier requests)."""
        if self.world is None:
            self.status.text = "no goal yet: choose <i>add goal</i> and click on the map"
            return
        self.seq = self.queue.request(self.params(), self.start)

    def _from_worker(self, result: Result):
        self.doc.add_next_tick_callback(partial(self._show, result))

    def _busy_from_worker(self, what):
        self.doc.add_next_tick_callback(partial(self._set_busy, what))

    def _set_busy(self, what):
        self.busy.text = "" if what is None else (
            f'{_SPINNER} <span data-testid="busy">solving {escape(what)} …</span>')

    def _show(self, r: Result):
        if r.seq != self.seq:
            return                          # a newer request is on its way
        e = r.entry
        if r.flow_only:
            if self.current is not None and e is self.current.entry:
                self.flow_src.data = {"x": e.flow_x, "y": e.flow_y}
                self.status.text = self._status_html(r)
            return
        self.current = r
        self.busy.text = ""
        if e is not None:
            self.img_src.data = {"image": [e.image]}
            self.cmap.update(low=e.low, high=e.high)
            none = np.zeros(0, np.float32)
            self.flow_src.data = {"x": none if e.flow_x is None else e.flow_x,
                                  "y": none if e.flow_y is None else e.flow_y}
        path = r.path
        if path is not None:
            self.path_src.data = {"x": path.points[:, 0], "y": path.points[:, 1]}
            self.path_r.glyph.line_color = _hex(path.label)
        else:
            self.path_src.data = {"x": [], "y": []}
        self.start_src.data = {"x": [] if r.start is None else [r.start[0]],
                               "y": [] if r.start is None else [r.start[1]]}
        self.status.text = self._status_html(r)
        self._say(r.error)

    def _status_html(self, r: Result) -> str:
        what = escape(r.params.describe())
        head = (f'<span data-testid="sigma" style="display:none">{escape(sigma_label(r.params.sigma))}'
                f'</span><span data-testid="seq" style="display:none">{r.seq}</span>{what}')
        if r.entry is not None:
            flow = "pending" if r.entry.flow_x is None else str(len(r.entry.flow_x))
            head += f'<span data-testid="flow" style="display:none">{flow}</span>'
        if r.entry is not None:
            s = r.entry.solution
            head += (f"<br>{s.iterations} iterations, {r.entry.solve_time:.2f} s"
                     f"{' (cached)' if r.cached else ''}")
        p = r.path
        if p is None:
            return head + ("<br>click on the map to set the start" if r.start is None else "")
        label = p.label
        if label.startswith("goal ") and self.goal_names:
            label += f" ({self.goal_names.get(int(label.split()[1]), '')})"
        return (head + f'<br>start: ({p.start[0]:.2f}, {p.start[1]:.2f}) m<span data-testid="start" '
                f'style="display:none">{p.start[0]!r},{p.start[1]!r}</span>'
                f'<br>outcome: <b><span data-testid="outcome">{escape(label)}</span></b>'
                f'<br>length: <span data-testid="length">{p.length:.4f}</span> m'
                f'<br>value at start: <span data-testid="value">{p.value_at_start:.6g}</span>'
                + (f"<br>{escape(p.message)}" if p.message else ""))

    def _ladder_status(self):
        keys = set(self.queue.cached_keys())
        p = self.params()
        n = sum(Params("hjb", s, p.gamma, p.control).key in keys for s in SIGMA_LADDER)
        self.ladder.text = (f"σ ladder: {n}/{len(SIGMA_LADDER)} solved" if self.queue.precompute
                            else "σ ladder: off")

    def _say(self, msg: str | None) -> None:
        """Show an error in the page (None clears it)."""
        self.error.text = "" if msg is None else (
            f'<span data-testid="error" style="color:#b00020">{escape(msg)}</span>')

    # ------------------------------------------------------------------ clicks
    def _tap(self, event):
        x, y = float(event.x), float(event.y)
        mode = self.mode.active
        if mode == 0:
            self.start = (x, y)
            self._say(None)
            self.replan()
            return
        self._edit_goal((x, y), add=(mode == 1))

    def _edit_goal(self, point, add: bool):
        from ..world import World

        i = np.floor((np.array(point)[::-1] - np.array(self.origin)[::-1]) / self.spacing + 0.5).astype(int)
        if np.any(i < 0) or np.any(i >= np.array(self.obstacle.shape)):
            self._say("that point is off the map")
            return
        goal = self.goal.copy()
        if add:
            if self.obstacle[tuple(i)]:
                self._say("a goal cannot lie in an obstacle")
                return
            yy, xx = np.indices(goal.shape)
            r = 1.5                                     # a goal disc of 1.5 cells
            goal |= ((yy - i[0]) ** 2 + (xx - i[1]) ** 2 <= r * r) & ~self.obstacle
        else:
            from scipy import ndimage

            labels, _ = ndimage.label(goal)
            k = labels[tuple(i)]
            if k == 0:
                self._say("no goal here: click on a goal")
                return
            goal &= labels != k
        self._say(None)
        self.goal = goal
        if not goal.any():
            self.world = None
        elif self.world is not None:
            self.world = self.world.replace(goal=goal)
        else:
            self.world = World(self.obstacle, goal, spacing=self.spacing, origin=self.origin)
        self.mask_src.data = {"image": [_rgba(self.obstacle, self.goal)]}
        self.queue.set_world(self.world)
        if self.world is None:
            self.path_src.data = {"x": [], "y": []}
        self.replan()

    # ------------------------------------------------------------------ exports
    def _send(self, name: str, mime: str, payload: bytes):
        self._n_download += 1
        self.download.data = {"name": [name], "mime": [mime],
                              "b64": [base64.b64encode(payload).decode("ascii")], "n": [self._n_download]}

    def _export(self, kind: str):
        r = self.current
        if r is None or r.entry is None:
            self._say("nothing solved yet")
            return
        if kind == "png":
            self._send("hjbplan-view.png", "image/png", self._png(r))
            return
        if r.path is None:
            self._say("no path: click on the map to set a start")
            return
        if kind == "csv":
            self._send("path.csv", "text/csv", path_csv(r.path.points).encode())
        else:
            s = path_summary(self.map_name, r.entry.solution, r.path, r.entry.solve_time)
            self._send("summary.json", "application/json", summary_json(s).encode())

    def _png(self, r: Result) -> bytes:
        import matplotlib.pyplot as plt

        from ..plotting import plot_solution

        fig = plot_solution(r.entry.solution, None, streamlines=bool(self.flow_box.active))
        if r.path is not None:
            pts = r.path.points
            ax = fig.axes[0]
            ax.plot(pts[:, 0], pts[:, 1], color=_hex(r.path.label), lw=2)
            ax.plot(pts[0, 0], pts[0, 1], "o", color="white", mec="black")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        return buf.getvalue()

    # ------------------------------------------------------------------ upload
    def _upload(self):
        values, names = self.upload.value, self.upload.filename
        values = [values] if isinstance(values, str) else list(values or [])
        names = [names] if isinstance(names, str) else list(names or [])
        if not values or len(values) != len(names):
            return
        msg = self._load_upload(names, values)
        self._say(msg)

    def _load_upload(self, names, values) -> str | None:
        """Read the uploaded files with the CLI's reader; the CLI's message on failure."""
        from ..maps import MapError

        raw = [base64.b64decode(v) for v in values]
        if sum(len(b) for b in raw) > MAX_UPLOAD_BYTES:
            return f"hjbplan: error: upload too large (over {MAX_UPLOAD_BYTES // 2**20} MiB)"
        tmp = tempfile.mkdtemp(prefix="hjbplan-upload-")
        try:
            files = {}
            for n, b in zip(names, raw, strict=True):
                safe = _safe_name(n)
                with open(os.path.join(tmp, safe), "wb") as fh:
                    fh.write(b)
                files[safe] = os.path.join(tmp, safe)
            main = next((f for f in files if f.lower().endswith((".yaml", ".yml"))), next(iter(files)))
            if not main.lower().endswith(UPLOAD_SUFFIXES):
                # e.g. a .scen names another file by path: the page never makes the server read one
                return (f"hjbplan: error: map file {main!r}: cannot be loaded from the page; upload one "
                        f"of {', '.join(UPLOAD_SUFFIXES)} (a .yaml with its image)")
            if main.lower().endswith((".yaml", ".yml")):
                bad = _yaml_image_outside(files[main], files)
                if bad:
                    return f"hjbplan: error: {bad}"
            try:
                world, ob, spacing, origin, _n, _g = load_source(files[main])
            except (MapError, ValueError) as e:
                return "hjbplan: error: " + str(e).replace(tmp + os.sep, "")
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        self.map_name, self.goal_names = main, {}
        self._grid(world, ob, spacing, origin)
        self.start = None
        self._reframe()
        self.queue.set_world(world)
        self.path_src.data = {"x": [], "y": []}
        self.start_src.data = {"x": [], "y": []}
        self.replan()
        return None

    def _reframe(self):
        x0, x1, y0, y1 = self.extent
        nanimg = np.full(self.obstacle.shape, np.nan, np.float32)
        for r in self.fig.renderers:
            g = r.glyph
            if hasattr(g, "dw"):
                g.update(x=x0, y=y0, dw=x1 - x0, dh=y1 - y0)
        self.img_src.data = {"image": [nanimg]}
        self.flow_src.data = {"x": np.zeros(0, np.float32), "y": np.zeros(0, np.float32)}
        self.mask_src.data = {"image": [_rgba(self.obstacle, self.goal)]}
        self.fig.x_range.update(start=x0, end=x1)
        self.fig.y_range.update(start=y0, end=y1)
        self.doc.title = f"hjbplan view {self.map_name}"


def _yaml_image_outside(yaml_path, files) -> str | None:
    """A Nav2 YAML must name an image uploaded with it (the page never makes the server read
    another path)."""
    import yaml

    try:
        with open(yaml_path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
        image = doc.get("image") if isinstance(doc, dict) else None
    except Exception:  # noqa: BLE001 - the reader itself reports a malformed file
        return None
    if isinstance(image, str) and _safe_name(image) != image or isinstance(image, str) and image not in files:
        return (f"map file {os.path.basename(yaml_path)!r}: its image {image!r:.80} was not uploaded "
                "with it; choose the YAML and its image together")
    return None


def make_app(source="paper-maze", *, flow: bool = True, precompute: bool = True, start=None):
    """The viewer as a :class:`bokeh.application.Application` (one :class:`Viewer` per page).

    ``source`` is checked here, once, so that a bad map fails before the server starts.
    """
    from bokeh.application import Application
    from bokeh.application.handlers.function import FunctionHandler

    load_source(source)

    def modify_doc(doc):
        Viewer(doc, source, flow=flow, precompute=precompute, start=start)

    return Application(FunctionHandler(modify_doc))


def _free_port(host: str) -> int:
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def serve(source="paper-maze", *, host: str = "127.0.0.1", port: int = 5006, open_browser: bool = True,
          allow_websocket_origin=(), flow: bool = True, precompute: bool = True, on_ready=None):
    """Serve the viewer with Bokeh's server (blocks until interrupted).

    Binds ``host`` (default loopback only); ``port = 0`` picks a free one. Websocket connections are
    accepted only from pages served as ``host:port`` (and ``localhost``/``127.0.0.1`` on loopback)
    plus ``allow_websocket_origin``. ``on_ready(url)`` is called once the server listens.
    """
    from bokeh.server.server import Server

    app = make_app(source, flow=flow, precompute=precompute)
    if port == 0:
        port = _free_port(host)
    origins = [f"{host}:{port}"]
    if host in ("127.0.0.1", "localhost", "::1"):
        origins += [f"localhost:{port}", f"127.0.0.1:{port}"]
    origins += list(allow_websocket_origin)
    server = Server({"/": app}, address=host, port=port, allow_websocket_origin=origins,
                    websocket_max_message_size=int(MAX_UPLOAD_BYTES * 1.4) + 2**20)
    server.start()
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{port}/"
    if on_ready is not None:
        on_ready(url)
    if open_browser:
        server.io_loop.add_callback(server.show, "/")
    try:
        server.io_loop.start()
    except KeyboardInterrupt:  # pragma: no cover
        pass
    finally:
        server.stop()
    return url

