"""Complete message definitions (rosbag2's ``ros2msg`` encoding) and type hashes.

rosbag2 stores, for each type, the .msg text followed by every type it uses,
each after a line of 80 '=' and a line ``MSG: pkg/msg/Type`` (rosbag2's
docs/message_definition_encoding.md). The texts and the RIHS01 hashes come
from the installed interface packages (``share/<pkg>/msg/<Type>.msg|.json``).
"""
from __future__ import annotations

import json
import re
from functools import lru_cache
from pathlib import Path

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
              "int32", "uint32", "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80


def _share(package):
    """share/<package> from the ament index, else beside the package's Python module
    (<prefix>/lib/pythonX.Y/site-packages/<package> -> <prefix>/share/<package>), as
    with ROS from PyPI, whose prefix is the virtual environment's."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(package))
    except (ImportError, LookupError):
        import importlib
        module = Path(importlib.import_module(package).__file__).resolve()
        return module.parents[4] / "share" / package


def _split(type_name):
    """'sensor_msgs/msg/PointCloud2' or 'sensor_msgs/PointCloud2' -> ('sensor_msgs', 'PointCloud2')."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f"not a message type name: {type_name!r}")


@lru_cache(maxsize=None)
def msg_text(type_name):
    package, name = _split(type_name)
    return (_share(package) / "msg" / f"{name}.msg").read_text()


def _field_types(text, package):
    """Non-primitive types a .msg text uses, as 'pkg/msg/Type'."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        if "=" in line[len(field_type):]:
            continue  # a constant ("uint8 KIND = 1"): primitive by definition
        base = re.sub(r"\[.*\]$", "", field_type)
        base = re.sub(r"<=\d+$", "", base)
        if base in PRIMITIVES:
            continue
        if base == "Header":
            base = "std_msgs/Header"
        pkg, name = _split(base) if "/" in base else (package, base)
        out.append(f"{pkg}/msg/{name}")
    return out


@lru_cache(maxsize=None)
def full_definition(type_name):
    """The ros2msg schema text of ``type_name`` with all its dependencies."""
    package, name = _split(type_name)
    top = msg_text(type_name)
    seen, order, stack = set(), [], list(_field_types(top, package))
    while stack:
        dep = stack.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        order.append(dep)
        stack.extend(_field_types(msg_text(dep), _split(dep)[0]))
    parts = [top.rstrip("\n")]
    for dep in order:
        parts.append(f"{SEPARATOR}\nMSG: {dep}\n{msg_text(dep).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


@lru_cache(maxsize=None)
def type_hash(type_name):
    """RIHS01 hash of the type, as ROS 2 Jazzy computes it (from the package's .json)."""
    package, name = _split(type_name)
    data = json.loads((_share(package) / "msg" / f"{name}.json").read_text())
    wanted = f"{package}/msg/{name}"
    for entry in data["type_hashes"]:
        if entry["type_name"] == wanted:
            return entry["hash_string"]
    raise KeyError(f"no type hash for {wanted}")


def type_name_of(msg_class):
    """'pkg/msg/Type' of a generated message class."""
    module = msg_class.__module__.split(".")
    return f"{module[0]}/msg/{msg_class.__name__}"


def message_class(type_name):
    """The Python class of 'pkg/msg/Type'."""
    import importlib
    package, name = _split(type_name)
    return getattr(importlib.import_module(f"{package}.msg"), name)
