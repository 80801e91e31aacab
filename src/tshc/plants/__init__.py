"""Plants: the machines tshc trains controllers for, one module each, the built-in ones written exactly like a
user's (:mod:`tshc.plants.plant` defines what a plant is, :mod:`tshc.plants.registry` which ones are known).

A plant module imports what it needs from here::

    from tshc.plants import Channel, Feature, Plant, sincos
"""

from tshc.plants.plant import (
    BUILTINS,
    DEG,
    ELEMENTARY,
    KMH,
    UNITS,
    Channel,
    Defaults,
    Feature,
    Mirror,
    Plant,
    PlantCodeError,
    TaskKind,
    check_plant_code,
    cos,
    floor,
    function_ast,
    sin,
    sincos,
    sqrt,
    tanh,
    wrap,
)
from tshc.plants.registry import (
    BUILTIN_PLANTS,
    DEFAULT_PLANT,
    ENTRY_POINT_GROUP,
    PlantError,
    get_plant,
    load_plant_ref,
    plant_names,
    register,
)

__all__ = [
    "BUILTINS",
    "DEG",
    "KMH",
    "BUILTIN_PLANTS",
    "DEFAULT_PLANT",
    "ELEMENTARY",
    "ENTRY_POINT_GROUP",
    "Channel",
    "Defaults",
    "Feature",
    "Mirror",
    "UNITS",
    "Plant",
    "PlantCodeError",
    "TaskKind",
    "PlantError",
    "check_plant_code",
    "cos",
    "floor",
    "function_ast",
    "get_plant",
    "load_plant_ref",
    "plant_names",
    "register",
    "sin",
    "sincos",
    "sqrt",
    "tanh",
    "wrap",
]
