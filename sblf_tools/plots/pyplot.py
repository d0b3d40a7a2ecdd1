"""matplotlib's pyplot, loaded on the first figure: importing it costs about 0.5 s, which every ``sblf`` command
would otherwise pay at start-up. On first use: the Agg backend (files only, deterministic bytes) and the rc
settings every figure of the package is drawn with."""

from __future__ import annotations

__all__ = ["plt"]

RC = {"svg.hashsalt": "sblf_tools", "figure.dpi": 100, "savefig.dpi": 110, "font.size": 9}


class _Pyplot:
    """Stands for ``matplotlib.pyplot``: the first attribute access imports and configures it."""

    _module = None

    def __getattr__(self, name: str):
        if _Pyplot._module is None:
            import matplotlib  # matplotlib: heavy, loaded on the first figure

            matplotlib.use("Agg")
            import matplotlib.pyplot as pyplot  # matplotlib: heavy, loaded on the first figure

            pyplot.rcParams.update(RC)
            _Pyplot._module = pyplot
        return getattr(_Pyplot._module, name)


plt = _Pyplot()
