"""tshc: Task Separation with Hill Climbing (Plessen 2017) -- tiny neural-network controllers that encode many
motion primitives, trained offline from a model and certified per task."""

__version__ = "0.1.0"
