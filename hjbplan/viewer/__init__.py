"""The interactive planner in the browser and in Jupyter (``pip install "hjbplan[viewer]"``).

Built on a **Bokeh server** application: Bokeh alone gives everything the viewer needs (image
glyphs with a colour bar, tap events in data coordinates, sliders, a file upload widget, a
thread-safe ``add_next_tick_callback`` for solves run off the UI thread, websocket origin checks,
and all its JavaScript served from the app's own server, so a page works offline) with fewer
dependencies than Panel, which is built on top of it; the same :class:`bokeh.application.Application`
runs under ``hjbplan view`` and inside Jupyter (``bokeh.io.show``).

* :func:`view` — the app for a :class:`~hjbplan.world.World`, a map file or ``"paper-maze"``;
* :func:`serve` — run it on a local Bokeh server (what ``hjbplan view`` does);
* :mod:`hjbplan.viewer.session` — the solve queue (no Bokeh needed);
* :mod:`hjbplan.viewer.export` — the path and summary in the formats of ``hjbplan plan``.

Bokeh is imported only when :func:`view` or :func:`serve` is called.
"""

from __future__ import annotations

__all__ = ["view", "serve"]


def _bokeh():
    try:
        import bokeh  # noqa: F401
    except ImportError as e:
        raise ImportError('the interactive viewer needs Bokeh: pip install "hjbplan[viewer]"') from e


def view(source="paper-maze", **kw):
    """The viewer app (a :class:`bokeh.application.Application`) for a World, a map path or
    ``"paper-maze"``; see :func:`hjbplan.viewer.app.make_app` for the options.

    In Jupyter::

        from bokeh.io import output_notebook, show
        import hjbplan
        output_notebook()
        show(hjbplan.view("paper-maze"))
    """
    _bokeh()
    from .app import make_app

    return make_app(source, **kw)


def serve(source="paper-maze", **kw):
    """Serve the viewer on a local Bokeh server; see :func:`hjbplan.viewer.app.serve`."""
    _bokeh()
    from .app import serve as _serve

    return _serve(source, **kw)
