"""tshc: Task Separation with Hill Climbing (Plessen 2017) -- tiny neural-network controllers that encode many
motion primitives, trained offline from a model and certified per task."""

__version__ = "0.1.0"

__all__ = ["Controller", "__version__"]


def __getattr__(name: str):
    """``tshc.Controller`` (the online controller, :class:`tshc.Controller`), imported on first use."""
    if name == "Controller":
        from tshc.online.controller import Controller

        return Controller
    raise AttributeError(f"module 'tshc' has no attribute {name!r}")
