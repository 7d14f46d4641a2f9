"""Vehicle URLs -> drivers, imported lazily; third parties add schemes by entry point.

sim://skid-steer?scenario=street
<scheme>://<rest>?key=value   (entry-point group "omniteleop.vehicles": scheme = "pkg.mod:func")
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from urllib.parse import parse_qsl, urlsplit

from drivers.base import Vehicle
from drivers.errors import VehicleNotAvailableError
from tracking.errors import ConfigError

ENTRY_POINT_GROUP = "omniteleop.vehicles"

# scheme -> "module:function"; the function takes (netloc_and_path, **options)
BUILTIN_SCHEMES = {
    "sim": "drivers.sim.vehicle:open_sim",
    "can": "drivers.can:open_can",
    "mavlink": "drivers.mavlink:open_mavlink",
}


def known_schemes() -> dict[str, str]:
    table = dict(BUILTIN_SCHEMES)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        table.setdefault(ep.name, ep.value)
    return table


def open_vehicle(url: str, **options) -> Vehicle:
    """Open the vehicle a URL names; options override the URL's query parameters.

    Raises VehicleNotAvailableError for an unknown scheme or a driver whose library is
    missing, ConfigError for a malformed URL or option.
    """
    if not isinstance(url, str) or "://" not in url:
        raise VehicleNotAvailableError(f"vehicle URL must look like scheme://..., got {url!r}")
    parts = urlsplit(url)
    table = known_schemes()
    target = table.get(parts.scheme)
    if target is None:
        raise VehicleNotAvailableError(
            f"unknown vehicle scheme {parts.scheme!r} in {url!r} "
            f"(known: {', '.join(sorted(table))})"
        )
    module_name, _, func_name = target.partition(":")
    try:
        func = getattr(importlib.import_module(module_name), func_name)
    except ImportError as exc:
        raise VehicleNotAvailableError(
            f"driver for {parts.scheme}:// cannot be loaded: {exc} (is its library installed?)"
        ) from exc
    query = dict(parse_qsl(parts.query, keep_blank_values=True))
    query.update(options)
    where = (parts.netloc + parts.path).strip("/")
    try:
        return func(where, **query)
    except ConfigError:
        raise
    except TypeError as exc:
        if "argument" not in str(exc):  # a bug in the driver, not an option
            raise
        raise ConfigError(f"bad option for {parts.scheme}:// in {url!r}: {exc}") from exc
    except ValueError as exc:  # an option that does not convert (int("x"), float("")...)
        raise ConfigError(f"bad option for {parts.scheme}:// in {url!r}: {exc}") from exc
