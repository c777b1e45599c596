"""MCAP recording and reading for ballcup_ros: ROS 2 bags that survive ``kill -9``.

The container is a bare ``.mcap`` file as ``ros2 bag record -s mcap`` (Jazzy) writes it, so
``ros2 bag info`` / ``ros2 bag play`` accept it and any MCAP tool (rosbags, Foxglove, the
``mcap`` CLI) reads it:

* profile ``ros2``; every channel has message encoding ``cdr``; every schema has encoding
  ``ros2msg``, a name ``pkg/msg/Type`` and as data the complete message definition exactly as
  rosbag2 assembles it: the type's ``.msg`` text, then for each dependency (depth first, each
  once, dependencies of a type in sorted order) ``"\\n"``, a line of 80 ``=``, a line
  ``MSG: pkg/Type`` and that type's ``.msg`` text. The ``.msg`` files are taken from the
  installed ROS wheels (``<prefix>/share/<pkg>/msg/``), see :func:`message_definition`.
* messages in chunks (zstd, lz4 or uncompressed); schema and channel records inside the chunk
  that first uses them; message indexes after each chunk; metadata records between chunks;
  a summary (schemas, channels, Statistics, chunk and metadata indexes, summary offsets) and
  the footer when the writer is closed.
* a metadata record named ``"bag"`` right after the header when ``metadata=`` is given (seed,
  parent bag, command line, ...), and whatever the caller adds with
  :meth:`BagWriter.write_metadata` (e.g. one ``"episode"`` record after each episode).

Crash semantics
---------------
The writer keeps the chunk in progress in memory. Bytes reach the file (the OS page cache, which
a ``kill -9`` of the writer does not lose) at exactly these moments:

1. :class:`BagWriter` construction: magic, header, the ``"bag"`` metadata record;
2. when the chunk in progress outgrows ``chunk_size`` (uncompressed bytes): it is compressed and
   written, followed by its message indexes;
3. :meth:`BagWriter.flush`, :meth:`BagWriter.write_metadata` and :meth:`BagWriter.close`: the
   chunk in progress (if any) is ended and written and Python's file buffer is emptied
   (``flush(sync=True)`` also fsyncs, against power loss).

:class:`BagReader` reads a file record by record with the ``mcap`` package's own readers
(``StreamReader`` over a bounded view of the file, so that a record cut short raises where it
is; ``breakup_chunk`` with CRC checks; ``SeekingReader`` for the summary of a complete file) and
keeps every record that is complete; a chunk is kept only whole (it decompresses and its CRC
checks out), so **the unit of loss is one chunk**. It
stops at the first record that is cut short or invalid, and reports it in
:attr:`BagReader.damage`. Therefore, after a ``kill -9``:

* everything written before the last *return* of ``flush()`` / ``write_metadata()`` is recovered
  exactly (messages, metadata records, in file order);
* of what was written after it, the chunks that were completed by size (point 2) and fully
  written are recovered too: a prefix, at chunk granularity, of the messages written since;
  nothing of the chunk in progress survives.

So a learner that calls ``write_metadata("episode", {...})`` (or ``flush()``) after each
episode loses at most the episode in progress; the messages of that episode that do survive are
the ones *after* the last ``"episode"`` record in file order (see :meth:`BagReader.entries`,
and ``repair(..., cut_after_last="episode")`` to drop them).

:func:`repair` rewrites a damaged (or any) bag into a complete one.

This module does not import rclpy. Callers pass CDR bytes (rclpy raw subscriptions,
``rclpy.serialization.serialize_message``) or message objects / dicts that mcap_ros2 encodes.
"""
from __future__ import annotations

import array
import importlib.metadata
import json
import importlib.util
import operator
import os
import re
import struct
import sys
import sysconfig
import zlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, NamedTuple

import yaml

from mcap.data_stream import RecordBuilder as _RecordBuilder
from mcap.exceptions import McapError as _McapError
from mcap.exceptions import RecordLengthLimitExceeded as _RecordTooLong
from mcap.exceptions import UnsupportedCompressionError as _UnsupportedCompression
from mcap.opcode import Opcode as _Opcode
from mcap.reader import SeekingReader as _SeekingReader
from mcap.records import Channel as _McapChannel
from mcap.records import Chunk as _McapChunk
from mcap.records import DataEnd as _McapDataEnd
from mcap.records import Footer as _McapFooter
from mcap.records import Header as _McapHeader
from mcap.records import Message as _McapMessage
from mcap.records import Metadata as _McapMetadata
from mcap.records import Schema as _McapSchema
from mcap.stream_reader import CRCValidationError as _CRCError
from mcap.stream_reader import StreamReader as _StreamReader
from mcap.stream_reader import breakup_chunk as _breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER as _MCAP_LIBRARY
from mcap.writer import MCAP0_MAGIC as _MCAP_MAGIC
from mcap.writer import CompressionType as _Compression
from mcap.writer import Writer as _McapWriter
from mcap_ros2.decoder import DecoderFactory as _DecoderFactory

try:
    import zstandard as _zstd
except ImportError:   # pragma: no cover - pinned in requirements.txt
    _zstd = None
try:
    import lz4.frame as _lz4
except ImportError:   # pragma: no cover
    _lz4 = None

__all__ = ["BagError", "BagWriter", "BagReader", "BagMessage", "RepairReport", "repair",
           "message_definition", "find_msg_file", "PROFILE", "MESSAGE_ENCODING",
           "SCHEMA_ENCODING", "bag_file", "reindex", "qos_profile", "qos_profiles", "qos_yaml",
           "parse_qos_yaml", "type_hash", "rosbag2_metadata", "read_bag_metadata",
           "ROSBAG2_VERSION", "ROS_DISTRO", "METADATA_FILE"]

#: MCAP profile of a ROS 2 bag
PROFILE = "ros2"
#: message encoding of every channel
MESSAGE_ENCODING = "cdr"
#: schema encoding of every schema
SCHEMA_ENCODING = "ros2msg"
#: the separator line of a ros2msg definition (80 '=')
SEPARATOR = "=" * 80
#: default uncompressed size (bytes) at which a chunk is ended by itself
DEFAULT_CHUNK_SIZE = 1024 * 1024
#: library string written into the header
LIBRARY = f"ballcup_ros.io.bag; {_MCAP_LIBRARY}"

_MAGIC = _MCAP_MAGIC
_U64 = 2 ** 64 - 1


def _record_size(record) -> int:
    """Bytes ``record`` takes in a file, as mcap serializes it."""
    rb = _RecordBuilder()
    record.write(rb)
    return rb.count


_FOOTER_SIZE = _record_size(_McapFooter(0, 0, 0))
_COMPRESSIONS = {"zstd": _Compression.ZSTD, "lz4": _Compression.LZ4, None: _Compression.NONE,
                 "none": _Compression.NONE, "": _Compression.NONE}
_TYPE_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/msg/([A-Za-z][A-Za-z0-9_]*)$")


class BagError(Exception):
    """A bag cannot be written or read as asked: not an MCAP file, not a ROS 2 bag (profile),
    a topic missing, a message definition not found, a damaged chunk, a closed writer, ..."""


# ============================================================================================
# Message definitions (the ros2msg schema text)
# ============================================================================================
# what rosbag2 (rosbag2_cpp LocalMessageDefinitionSource) matches as a field type in a .msg
_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
# rosbag2's list, plus wstring (rosbag2 would look for a pkg/wstring.msg and fall back to IDL)
_PRIMITIVES = frozenset("bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 "
                        "int64 uint64 string wstring".split())


def _split_type(msg_type: str) -> tuple[str, str]:
    m = _TYPE_RE.match(msg_type)
    if not m:
        raise ValueError(f"message type {msg_type!r} is not of the form 'pkg/msg/Type' "
                         "(e.g. 'sensor_msgs/msg/JointState')")
    return m.group(1), m.group(2)


def _share_dirs(pkg: str) -> list[Path]:
    """Candidate ``share/<pkg>`` directories, most specific first (see :func:`find_msg_file`)."""
    dirs: list[Path] = []

    def add(p: Path) -> None:
        if p not in dirs:
            dirs.append(p)

    # 1. next to the Python package of the same name (the wheel's prefix)
    try:
        spec = importlib.util.find_spec(pkg)
    except (ImportError, ValueError):
        spec = None
    if spec is not None:
        locations = list(spec.submodule_search_locations or [])
        if spec.origin and spec.origin not in ("built-in", "frozen", "namespace"):
            locations.append(str(Path(spec.origin).parent))
        for loc in locations:
            for parent in list(Path(loc).resolve().parents)[:5]:
                if (parent / "share" / pkg).is_dir():
                    add(parent / "share" / pkg)
    # 2. the interpreter's prefixes
    for prefix in (sys.prefix, sysconfig.get_paths().get("data"), sys.base_prefix):
        if prefix:
            add(Path(prefix) / "share" / pkg)
    # 3. an ament prefix path, if one is set (a sourced ROS install)
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            add(Path(prefix) / "share" / pkg)
    return dirs


def _from_wheel_record(pkg: str, name: str) -> Path | None:
    """The .msg file as listed in the wheel's RECORD (``ros-<pkg>`` distribution)."""
    suffix = f"share/{pkg}/msg/{name}.msg"
    for dist_name in (f"ros-{pkg.replace('_', '-')}", pkg, pkg.replace("_", "-")):
        try:
            files = importlib.metadata.distribution(dist_name).files or []
        except importlib.metadata.PackageNotFoundError:
            continue
        for f in files:
            if str(f).replace("\\", "/").endswith(suffix):
                p = Path(f.locate())
                if p.is_file():
                    return p
    return None


@lru_cache(maxsize=None)
def find_msg_file(pkg: str, name: str) -> Path:
    """Locate ``<pkg>/msg/<name>.msg`` among the installed ROS packages.

    Looked for, in this order: ``share/<pkg>/msg/`` under the prefix of the importable Python
    package ``<pkg>`` (where the PyPI ROS wheels put it), the wheel's file list
    (``importlib.metadata``), ``sys.prefix``/``sysconfig`` data/``sys.base_prefix``, then every
    entry of ``AMENT_PREFIX_PATH`` (which need not be set).

    Parameters
    ----------
    pkg, name : str
        Package and type name, e.g. ``"sensor_msgs"``, ``"JointState"``.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    BagError
        When the file is nowhere; the message lists the places searched.
    """
    dirs = _share_dirs(pkg)
    for d in dirs:
        p = d / "msg" / f"{name}.msg"
        if p.is_file():
            return p
    p = _from_wheel_record(pkg, name)
    if p is not None:
        return p
    searched = "\n  ".join(str(d / "msg") for d in dirs)
    raise BagError(f"no message definition for {pkg}/msg/{name}: {name}.msg not found in\n  "
                   f"{searched}\nnor in the files of a 'ros-{pkg.replace('_', '-')}' wheel. "
                   f"Install the package that defines it (pip install "
                   f"ros-jazzy-<...> / ros-{pkg.replace('_', '-')}), or pass "
                   "BagWriter(definitions={type: text}).")


def _msg_dependencies(text: str, package: str) -> list[str]:
    """Field types of a .msg text that are messages, as rosbag2 finds them, sorted."""
    deps = set()
    for m in _FIELD_TYPE_RE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)


def _dep_file(dep: str) -> Path:
    parts = dep.split("/")
    if len(parts) == 2:
        return find_msg_file(parts[0], parts[1])
    if len(parts) == 3:
        return find_msg_file(parts[0], parts[2])
    raise BagError(f"field type {dep!r} is not understood")


@lru_cache(maxsize=None)
def message_definition(msg_type: str) -> str:
    """The complete ``ros2msg`` definition of ``msg_type``, as rosbag2 writes it into a bag.

    The type's ``.msg`` text, then for each dependency not yet included (depth first,
    dependencies of each type in sorted order): ``"\\n"``, 80 ``=`` and ``"\\n"``,
    ``"MSG: pkg/Type\\n"`` and the dependency's text (its own dependencies follow it). The
    ``.msg`` texts are used byte for byte as installed (:func:`find_msg_file`).

    Parameters
    ----------
    msg_type : str
        ``pkg/msg/Type``, e.g. ``"sensor_msgs/msg/JointState"``.

    Returns
    -------
    str

    Raises
    ------
    ValueError
        ``msg_type`` is not of the form ``pkg/msg/Type``.
    BagError
        A ``.msg`` file (of the type or of a dependency) is not installed.
    """
    pkg, name = _split_type(msg_type)
    seen: set[str] = set()

    def text_of(path: Path) -> str:
        return path.read_text(encoding="utf-8")

    def append(path: Path, package: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"message definition of {msg_type} nests too deeply")
        text = text_of(path)
        out = text
        for dep in _msg_dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            try:
                dep_path = _dep_file(dep)
            except BagError as exc:
                raise BagError(f"definition of {msg_type} needs {dep}: {exc}") from None
            out += "\n" + SEPARATOR + "\n" + "MSG: " + dep + "\n"
            out += append(dep_path, dep.split("/")[0], depth - 1)
        return out

    return append(find_msg_file(pkg, name), pkg, 50)


# ============================================================================================
# rosbag2 bag folders: QoS profiles, type hashes, metadata.yaml
# ============================================================================================
#: rosbag2 metadata version of metadata.yaml (what Jazzy's rosbag2 writes)
ROSBAG2_VERSION = 9
#: ``ros_distro`` of metadata.yaml and of the ``"rosbag2"`` metadata record of a folder bag
ROS_DISTRO = "jazzy"
#: the metadata file of a bag folder
METADATA_FILE = "metadata.yaml"
#: channel metadata keys, as rosbag2_storage_mcap writes them
QOS_KEY = "offered_qos_profiles"
TYPE_HASH_KEY = "topic_type_hash"

# policy names by rmw value (rmw_qos_*_policy_t; names as rmw_qos_*_policy_to_str gives them)
_POLICIES = {
    "history": ("system_default", "keep_last", "keep_all", "unknown"),
    "reliability": ("system_default", "reliable", "best_effort", "unknown", "best_available"),
    "durability": ("system_default", "transient_local", "volatile", "unknown", "best_available"),
    "liveliness": ("system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown",
                   "best_available"),
}
_QOS_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")
_QOS_DEFAULTS = {"history": "keep_last", "depth": 10, "reliability": "reliable",
                 "durability": "volatile", "liveliness": "system_default",
                 "avoid_ros_namespace_conventions": False}


def _policy(kind: str, value: Any) -> str:
    names = _POLICIES[kind]
    if isinstance(value, str):
        if value.lower() in names:
            return value.lower()
    else:
        name = getattr(value, "name", None)          # rclpy's policy enums
        if isinstance(name, str) and name.lower() in names:
            return name.lower()
        if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < len(names):
            return names[value]                     # rmw value (rosbag2 metadata < 9)
    raise ValueError(f"QoS {kind} {value!r} is not one of {', '.join(names)}")


def _qos_duration(value: Any) -> dict[str, int]:
    if isinstance(value, Mapping):
        return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    ns = getattr(value, "nanoseconds", value)       # rclpy Duration, or integer nanoseconds
    if isinstance(ns, bool) or not isinstance(ns, int):
        raise ValueError(f"QoS duration {value!r} is neither {{sec, nsec}}, a Duration nor ns")
    sec, nsec = divmod(ns, 10**9)
    return {"sec": sec, "nsec": nsec}


def qos_profile(qos: Any) -> dict:
    """One QoS profile as rosbag2 (metadata version 9) writes it: ``{history, depth,
    reliability, durability, deadline: {sec, nsec}, lifespan, liveliness,
    liveliness_lease_duration, avoid_ros_namespace_conventions}`` with the policies as names
    (``"keep_last"``, ``"reliable"``, ``"transient_local"``, ...).

    Parameters
    ----------
    qos : rclpy.qos.QoSProfile, mapping or object
        An rclpy profile (or any object with its attributes), or a mapping in rosbag2's form
        (version 9 names or the rmw numbers of older versions; keys left out take rclpy's
        defaults: keep last 10, reliable, volatile, zero durations).

    Raises
    ------
    ValueError
        A policy or duration that is not understood.
    """
    def get(key, default=None):
        if isinstance(qos, Mapping):
            return qos.get(key, default)
        return getattr(qos, key, default)

    out: dict[str, Any] = {}
    for key in ("history", "depth", "reliability", "durability"):
        value = get(key, _QOS_DEFAULTS[key])
        out[key] = int(value) if key == "depth" else _policy(key, value)
    out["deadline"] = _qos_duration(get("deadline", 0))
    out["lifespan"] = _qos_duration(get("lifespan", 0))
    out["liveliness"] = _policy("liveliness", get("liveliness", _QOS_DEFAULTS["liveliness"]))
    out["liveliness_lease_duration"] = _qos_duration(get("liveliness_lease_duration", 0))
    out["avoid_ros_namespace_conventions"] = bool(get("avoid_ros_namespace_conventions", False))
    return out


def qos_profiles(qos: Any) -> list[dict]:
    """:func:`qos_profile` of a profile, or of each of a list of profiles; None gives []."""
    if qos is None:
        return []
    if isinstance(qos, (list, tuple)):
        return [qos_profile(q) for q in qos]
    return [qos_profile(qos)]


class _Rosbag2Dumper(yaml.SafeDumper):
    """PyYAML's safe dumper, with sequences indented under their key as yaml-cpp does."""

    def increase_indent(self, flow=False, indentless=False):
        return super().increase_indent(flow, False)


def _yaml(data: Any) -> str:
    return yaml.dump(data, Dumper=_Rosbag2Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=1 << 16)


def qos_yaml(profiles: list[dict]) -> str:
    """The ``offered_qos_profiles`` string of an MCAP channel (the YAML list of the profiles,
    as rosbag2 serializes it); ``""`` for none."""
    return _yaml([qos_profile(p) for p in profiles]).rstrip("\n") if profiles else ""


def parse_qos_yaml(text: Any) -> list[dict]:
    """The profiles of an ``offered_qos_profiles`` value (a YAML string, or a list as in a
    version 9 metadata.yaml), normalized by :func:`qos_profile`. Raises ValueError."""
    if text in (None, ""):
        return []
    if isinstance(text, (str, bytes)):
        try:
            text = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"offered_qos_profiles is not YAML: {exc}") from None
        if text is None:
            return []
    if not isinstance(text, list):
        raise ValueError(f"offered_qos_profiles is not a list of profiles: {text!r}")
    return [qos_profile(p) for p in text]


@lru_cache(maxsize=None)
def type_hash(msg_type: str) -> str:
    """The ``RIHS01_...`` type description hash of an installed message type, as rosidl
    generated it (``share/<pkg>/msg/<Type>.json`` beside the ``.msg``: the hash rclpy/rclcpp
    announce), or ``""`` when that file is not there."""
    pkg, name = _split_type(msg_type)
    try:
        path = find_msg_file(pkg, name).with_suffix(".json")
        data = json.loads(path.read_text(encoding="utf-8"))
        for entry in data["type_hashes"]:
            if entry["type_name"] == msg_type:
                return str(entry["hash_string"])
    except (BagError, OSError, ValueError, KeyError, TypeError):
        pass
    return ""


def rosbag2_metadata(file_name: str, topics: Iterable[Mapping[str, Any]], *,
                     start_ns: int | None, end_ns: int | None,
                     custom_data: Mapping[str, str] | None = None) -> dict:
    """The content of a bag folder's ``metadata.yaml`` (rosbag2 version 9, as Jazzy writes it)
    for one MCAP file.

    Parameters
    ----------
    file_name : str
        The ``.mcap`` file, relative to the folder.
    topics : iterable of mappings
        ``{"name", "type", "qos": [profiles], "type_hash", "count"}`` per topic, in order.
    start_ns, end_ns : int or None
        Earliest and latest log time (None without messages).
    custom_data : dict[str, str], optional
    """
    topics = list(topics)
    count = sum(int(t["count"]) for t in topics)
    start = int(start_ns) if start_ns is not None and count else 0
    duration = max(0, int(end_ns) - start) if end_ns is not None and count else 0
    info = {
        "version": ROSBAG2_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [{
            "topic_metadata": {
                "name": t["name"], "type": t["type"], "serialization_format": MESSAGE_ENCODING,
                "offered_qos_profiles": [qos_profile(p) for p in t.get("qos") or []],
                "type_description_hash": t.get("type_hash") or ""},
            "message_count": int(t["count"])} for t in topics],
        # MCAP chunk compression is the storage's own, not rosbag2's file/message compression
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": dict(custom_data or {}),
        "ros_distro": ROS_DISTRO,
    }
    return {"rosbag2_bagfile_information": info}


def _write_metadata_file(folder: Path, content: dict, sync: bool = False) -> None:
    """Write ``folder/metadata.yaml`` atomically (a temporary file renamed over it)."""
    path = folder / METADATA_FILE
    tmp = folder / (METADATA_FILE + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(_yaml(content))
        f.flush()
        if sync:
            os.fsync(f.fileno())
    os.replace(tmp, path)


def read_bag_metadata(folder: str | os.PathLike) -> dict | None:
    """``rosbag2_bagfile_information`` of ``folder/metadata.yaml``; None when there is none or
    it does not parse as such."""
    try:
        data = yaml.safe_load((Path(folder) / METADATA_FILE).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    return info if isinstance(info, dict) else None


def bag_file(path: str | os.PathLike) -> Path:
    """The ``.mcap`` file of a bag given as the file or as its rosbag2 folder.

    For a folder: the file its ``metadata.yaml`` names (``relative_file_paths``), else the
    single ``*.mcap`` inside.

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    BagError
        A folder without a ``.mcap`` file, with several and no metadata.yaml naming one, or
        split into several files (not read here).
    """
    path = Path(path)
    if not path.is_dir():
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such file or folder")
        return path
    info = read_bag_metadata(path)
    names = info.get("relative_file_paths") if info else None
    if isinstance(names, list) and names:
        if len(names) > 1:
            raise BagError(f"{path}: a bag split into {len(names)} files "
                           f"({', '.join(map(str, names))}); read each file by itself")
        name = Path(str(names[0])).name         # relative to the folder, as rosbags reads it
        if (path / name).is_file():
            return path / name
    found = sorted(p for p in path.glob("*.mcap") if p.is_file())
    if len(found) == 1:
        return found[0]
    if not found:
        raise BagError(f"{path}: a folder without a .mcap file (nor a {METADATA_FILE} naming "
                       "one): not a bag")
    raise BagError(f"{path}: a folder with {len(found)} .mcap files "
                   f"({', '.join(p.name for p in found)}) and no {METADATA_FILE} naming one")


# ============================================================================================
# Writing
# ============================================================================================
def _check_strings(what: str, values: Mapping[str, str]) -> dict[str, str]:
    if not isinstance(values, Mapping):
        raise TypeError(f"{what} must be a dict[str, str], not {type(values).__name__}")
    out = {}
    for k, v in values.items():
        if not isinstance(k, str) or not isinstance(v, str):
            raise TypeError(f"{what} must map str to str; got {k!r}: {v!r} "
                            f"({type(k).__name__}: {type(v).__name__}); convert values with str()")
        out[k] = v
    return out


def _time(value: Any, what: str) -> int:
    if value.__class__ is not int:
        try:
            value = operator.index(value)
        except TypeError:
            raise TypeError(f"{what} must be an integer number of nanoseconds, not "
                            f"{type(value).__name__} {value!r}") from None
    if not 0 <= value <= _U64:
        raise ValueError(f"{what} must be in [0, 2**64), got {value}")
    return value


def _rclpy_type_name(obj: Any) -> str | None:
    """``pkg/msg/Type`` of an rclpy (rosidl_generator_py) message object, else None."""
    cls = type(obj)
    if not hasattr(cls, "get_fields_and_field_types"):
        return None
    parts = cls.__module__.split(".")
    if len(parts) >= 2:
        return f"{parts[0]}/{parts[1]}/{cls.__name__}"
    return None


def _plain(value: Any) -> Any:
    """Message objects (rclpy, mcap_ros2's decoded ones, SimpleNamespace), dicts, tuples and
    numpy arrays to what mcap_ros2's encoder takes: dicts, lists, scalars, bytes."""
    if value is None or isinstance(value, (bytes, bytearray, str, bool, int, float)):
        return value
    if isinstance(value, array.array):
        return value
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    fields = getattr(type(value), "get_fields_and_field_types", None)
    if fields is not None:                      # rclpy message
        return {f: _plain(getattr(value, f)) for f in fields()}
    tolist = getattr(value, "tolist", None)     # numpy arrays and scalars
    if callable(tolist):
        return tolist()
    slots = getattr(type(value), "__slots__", None)
    if slots:                                   # mcap_ros2 decoded messages
        if isinstance(slots, str):
            slots = (slots,)
        return {s: _plain(getattr(value, s)) for s in slots if hasattr(value, s)}
    if hasattr(value, "__dict__"):              # SimpleNamespace, plain objects
        return {k: _plain(v) for k, v in vars(value).items() if not k.startswith("_")}
    return value


class BagWriter:
    """Writes a ROS 2 bag: a rosbag2 bag folder, or one bare ``.mcap`` file (see the module
    docstring for the format).

    Parameters
    ----------
    path : str or os.PathLike
        A path ending in ``.mcap``: that file, created or overwritten. Any other path: a rosbag2
        bag folder, as ``ros2 bag record -s mcap`` writes it: ``<path>/<name>_0.mcap`` (``name``
        the folder's name) and ``<path>/metadata.yaml`` (rosbag2 version 9), rewritten at every
        :meth:`flush` / :meth:`write_metadata` / :meth:`close` so that a killed writer leaves a
        folder ``ros2 bag`` and rosbags open. The folder is created; one that exists must be
        empty (like rosbag2, a bag folder is never overwritten).
    compression : {"zstd", "lz4", None}
        Compression of the chunks.
    metadata : dict[str, str], optional
        Written at once as a metadata record named ``"bag"`` (seed, parent bag, command line,
        ...). None writes no ``"bag"`` record.
    chunk_size : int
        Uncompressed size (bytes) past which a chunk is ended and written by itself, between
        flushes. The chunk in progress is what a ``kill -9`` loses.
    definitions : dict[str, str], optional
        Complete ``ros2msg`` definitions by type, used instead of the installed ``.msg``
        files (:func:`message_definition`) for those types.
    qos_of : dict, optional
        ``{topic: QoS profile}`` (an rclpy ``QoSProfile``, a rosbag2-style dict, or a list of
        them): the offered QoS recorded for those topics (see :meth:`declare_topic`).
    file_name : str, optional
        Name of the ``.mcap`` file inside a bag folder (default ``<folder name>_0.mcap``).
    folder : bool, optional
        Write a bag folder (True) or a bare file (False) whatever ``path`` ends in; None (the
        default) decides by the ``.mcap`` suffix.

    Notes
    -----
    Not thread-safe: write from one thread. Use it as a context manager or call
    :meth:`close`; a writer that is never closed leaves a file without summary, which
    :class:`BagReader` reads like a cut one (everything up to the last flush) and
    :func:`repair` completes.

    Every channel carries, as rosbag2 writes it, ``offered_qos_profiles`` (YAML; ``""`` for a
    topic whose QoS was not declared) and ``topic_type_hash`` (``RIHS01_...`` of the installed
    type, ``""`` for a type given by ``definitions``).

    Examples
    --------
    >>> with BagWriter("run.mcap", metadata={"seed": "3"}) as w:     # doctest: +SKIP
    ...     for tick in range(2000):
    ...         w.write("/joint_states", "sensor_msgs/msg/JointState", cdr, t_ns)
    ...     w.write_metadata("episode", {"index": "0", "reward": "0.7"})   # ends the chunk
    """

    def __init__(self, path: str | os.PathLike, *, compression: str | None = "zstd",
                 metadata: Mapping[str, str] | None = None,
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 definitions: Mapping[str, str] | None = None,
                 qos_of: Mapping[str, Any] | None = None,
                 file_name: str | None = None, folder: bool | None = None):
        if compression not in _COMPRESSIONS:
            raise ValueError(f"compression must be 'zstd', 'lz4' or None, not {compression!r}")
        if compression == "zstd" and _zstd is None:   # pragma: no cover
            raise BagError("zstd compression needs the 'zstandard' package")
        if compression == "lz4" and _lz4 is None:     # pragma: no cover
            raise BagError("lz4 compression needs the 'lz4' package")
        if not hasattr(_McapWriter, "flush"):   # pragma: no cover - mcap is pinned (1.6)
            raise BagError("ballcup_ros.io.bag needs an mcap whose Writer has flush() (mcap 1.6)")
        if int(chunk_size) < 1:
            raise ValueError("chunk_size must be positive")
        bag_meta = None if metadata is None else _check_strings("metadata", metadata)
        self._definitions = {k: str(v) for k, v in (definitions or {}).items()}
        for k in self._definitions:
            _split_type(k)
        self.path = Path(path)
        self.folder: Path | None = None
        self._qos: dict[str, list[dict]] = {}            # topic -> declared QoS profiles
        self._declared: dict[str, str] = {}              # topic -> declared type
        for topic, profile in (qos_of or {}).items():
            self._qos[topic] = qos_profiles(profile)
        if not (self.path.suffix != ".mcap" if folder is None else folder):
            self.file_path = self.path
        else:
            folder = self.path
            if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
                raise BagError(f"{folder}: exists and is not an empty folder; a bag folder is "
                               "not overwritten (give a new folder, or a .mcap path)")
            folder.mkdir(parents=True, exist_ok=True)
            name = file_name or f"{folder.name}_0.mcap"
            if Path(name).name != name or not name.endswith(".mcap"):
                raise ValueError(f"file_name must be a plain name ending in .mcap, not {name!r}")
            self.folder = folder
            self.file_path = folder / name
        self._custom_data = dict(bag_meta or {})
        self._topic_info: dict[str, dict] = {}          # topic -> {type, qos, type_hash}
        self._topic_counts: dict[str, int] = {}
        self._t0: int | None = None
        self._t1: int | None = None
        self.compression = compression if compression not in ("none", "") else None
        self._file = open(self.file_path, "wb")
        self._closed = False
        try:
            self._writer = _McapWriter(self._file, chunk_size=int(chunk_size),
                                       compression=_COMPRESSIONS[compression],
                                       use_chunking=True, use_statistics=True,
                                       use_summary_offsets=True, repeat_channels=True,
                                       repeat_schemas=True, enable_crcs=True)
            self._writer.start(profile=PROFILE, library=LIBRARY)
            if bag_meta is not None:
                self._writer.add_metadata("bag", bag_meta)
            if self.folder is not None:      # as rosbag2_storage_mcap records the distribution
                self._writer.add_metadata("rosbag2", {"ROS_DISTRO": ROS_DISTRO})
            self._file.flush()
            self._write_bag_metadata()
        except BaseException:
            self._file.close()
            raise
        self._channels: dict[str, tuple[int, str]] = {}   # topic -> (channel id, type)
        self._schemas: dict[str, int] = {}                # type -> schema id
        self._encoders: dict[str, Any] = {}               # type -> mcap_ros2 encoder
        self._count = 0

    # -- properties ----------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        """True once :meth:`close` ran."""
        return self._closed

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return self._count

    def topics(self) -> dict[str, str]:
        """Topics registered so far: ``{topic: msg_type}``."""
        return {t: ty for t, (_, ty) in self._channels.items()}

    # -- registration --------------------------------------------------------------------------
    def _definition(self, msg_type: str) -> str:
        text = self._definitions.get(msg_type)
        return text if text is not None else message_definition(msg_type)

    def _register(self, topic: str, msg_type: str,
                  channel_metadata: Mapping[str, str] | None = None) -> tuple[int, str]:
        self._check_open()
        if not isinstance(topic, str) or not topic:
            raise ValueError(f"topic must be a non-empty str, not {topic!r}")
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != msg_type:
                raise BagError(f"topic {topic!r} is recorded as {known[1]}; cannot write "
                               f"{msg_type!r} to it")
            return known
        _split_type(msg_type)
        declared = self._declared.get(topic)
        if declared is not None and declared != msg_type:
            raise BagError(f"topic {topic!r} is declared as {declared}; cannot write "
                           f"{msg_type!r} to it")
        if channel_metadata is None:
            channel_metadata = {
                QOS_KEY: qos_yaml(self._qos.get(topic, [])),
                TYPE_HASH_KEY: "" if msg_type in self._definitions else type_hash(msg_type)}
        channel_metadata = dict(channel_metadata)
        try:
            recorded_qos = parse_qos_yaml(channel_metadata.get(QOS_KEY, ""))
        except ValueError:
            recorded_qos = []
        schema_id = self._schemas.get(msg_type)
        if schema_id is None:
            text = self._definition(msg_type)
            schema_id = self._writer.register_schema(msg_type, SCHEMA_ENCODING,
                                                     text.encode("utf-8"))
            self._schemas[msg_type] = schema_id
        cid = self._writer.register_channel(topic, MESSAGE_ENCODING, schema_id,
                                            channel_metadata)
        self._channels[topic] = (cid, msg_type)
        self._topic_info[topic] = {"type": msg_type, "qos": recorded_qos,
                                   "type_hash": channel_metadata.get(TYPE_HASH_KEY, "")}
        self._topic_counts.setdefault(topic, 0)
        return cid, msg_type

    def declare_topic(self, topic: str, msg_type: str, qos: Any = None) -> None:
        """Say which type ``topic`` has and with which QoS its publishers offer it, before its
        first message; its channel is written with its first message (a declared topic that
        never gets one is not in the bag).

        Parameters
        ----------
        topic : str
        msg_type : str
            ``pkg/msg/Type``.
        qos : rclpy.qos.QoSProfile, dict or list of them, optional
            The offered QoS (see :func:`qos_profile`), recorded in the channel's
            ``offered_qos_profiles`` and in metadata.yaml: ``ros2 bag play`` and the ``replay``
            executable publish the topic with it (e.g. a latched topic: reliable, transient
            local, depth 1). None keeps what was declared before (or nothing).

        Raises
        ------
        BagError
            The topic has another type, or its channel is already written with another QoS.
        ValueError
            A QoS that is not understood.
        """
        self._check_open()
        _split_type(msg_type)
        profiles = None if qos is None else qos_profiles(qos)
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != msg_type:
                raise BagError(f"topic {topic!r} is recorded as {known[1]}, not {msg_type}")
            if profiles is not None and profiles != self._topic_info[topic]["qos"]:
                raise BagError(f"topic {topic!r} is already recorded with QoS "
                               f"{self._topic_info[topic]['qos']}; cannot change it to "
                               f"{profiles}")
            return
        declared = self._declared.get(topic)
        if declared is not None and declared != msg_type:
            raise BagError(f"topic {topic!r} is declared as {declared}, not {msg_type}")
        self._declared[topic] = msg_type
        if profiles is not None:
            self._qos[topic] = profiles

    def add_topic(self, topic: str, msg_type: str, qos: Any = None) -> None:
        """Register ``topic`` with ``msg_type`` (and its offered ``qos``, as for
        :meth:`declare_topic`) before its first message.

        Optional (``write`` registers on first use); it makes a missing message definition or
        a type conflict fail at start-up instead of after the first episode.
        """
        self.declare_topic(topic, msg_type, qos)
        self._register(topic, msg_type)

    def _encoder(self, msg_type: str):
        enc = self._encoders.get(msg_type)
        if enc is None:
            try:
                from mcap_ros2._dynamic import serialize_dynamic  # private module: fail here, not at import
            except ImportError as exc:   # pragma: no cover - mcap-ros2-support is pinned
                raise BagError("encoding message objects needs mcap_ros2._dynamic."
                               "serialize_dynamic (mcap-ros2-support 0.5/0.6); pass CDR "
                               f"bytes instead ({exc})") from None
            encoders = serialize_dynamic(msg_type, self._definition(msg_type))
            enc = encoders.get(msg_type)
            if enc is None:   # pragma: no cover
                raise BagError(f"mcap_ros2 could not build an encoder for {msg_type}")
            self._encoders[msg_type] = enc
        return enc

    def _encode(self, msg_type: str, data: Any) -> bytes:
        rclpy_type = _rclpy_type_name(data)
        if rclpy_type is not None:
            if rclpy_type != msg_type:
                raise TypeError(f"message object is a {rclpy_type}, written as {msg_type}")
            # Not rclpy.serialization.serialize_message, though faster: it returns its size
            # *estimate*, 4 junk bytes longer per empty float64 sequence (e.g. a JointState
            # without efforts), which strict readers such as rosbags reject.
        try:
            return self._encoder(msg_type)(_plain(data))
        except (ValueError, TypeError, NotImplementedError, AttributeError, struct.error) as exc:
            raise TypeError(f"cannot encode {type(data).__name__} as {msg_type}: {exc}") from exc

    # -- writing -------------------------------------------------------------------------------
    def write(self, topic: str, msg_type: str, data: Any, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one message.

        Parameters
        ----------
        topic : str
            The topic; registered on first use (a topic keeps its type).
        msg_type : str
            ``pkg/msg/Type``, e.g. ``"sensor_msgs/msg/JointState"``.
        data : bytes or message
            CDR bytes (``bytes``/``bytearray``/``memoryview``: the fast path, written as they
            are, e.g. from a raw rclpy subscription or
            ``rclpy.serialization.serialize_message``), or a message to encode with mcap_ros2:
            an rclpy message object, a message decoded by :class:`BagReader`, a dict or any
            object with the fields as attributes (missing fields are zero/empty; numpy arrays
            are fine).
        log_time_ns : int
            Receive / record time, nanoseconds (what ``ros2 bag play`` replays by).
        publish_time_ns : int, optional
            Publish time, nanoseconds; defaults to ``log_time_ns``.

        Raises
        ------
        BagError
            Writer closed; the topic has another type; no definition for ``msg_type``.
        TypeError, ValueError
            Bad times, type names, or an object that does not encode as ``msg_type``.
        """
        if self._closed:
            raise BagError(f"{self.path}: writer is closed")
        known = self._channels.get(topic)
        if known is None or known[1] != msg_type:
            known = self._register(topic, msg_type)
        cls = data.__class__
        if cls is not bytes:
            if cls is bytearray or cls is memoryview:
                data = bytes(data)
            else:
                data = self._encode(msg_type, data)
        log_time_ns = _time(log_time_ns, "log_time_ns")
        publish_time_ns = (log_time_ns if publish_time_ns is None
                           else _time(publish_time_ns, "publish_time_ns"))
        self._writer.add_message(known[0], log_time_ns, data, publish_time_ns)
        self._count += 1
        counts = self._topic_counts
        counts[topic] = counts[topic] + 1
        if self._t0 is None or log_time_ns < self._t0:
            self._t0 = log_time_ns
        if self._t1 is None or log_time_ns > self._t1:
            self._t1 = log_time_ns

    def write_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """Append a metadata record (e.g. ``name="episode"``) and flush.

        The chunk in progress is ended first, so that the record follows every message written
        before it in file order, and the file is flushed after it: when this returns, the
        record and everything before it survive a ``kill -9``.

        Parameters
        ----------
        name : str
        values : dict[str, str]
        """
        self._check_open()
        if not isinstance(name, str):
            raise TypeError(f"metadata name must be a str, not {type(name).__name__}")
        values = _check_strings(f"metadata {name!r}", values)
        self._writer.flush()
        self._writer.add_metadata(name, values)
        self._file.flush()
        self._write_bag_metadata()

    def flush(self, sync: bool = False) -> None:
        """End the chunk in progress and write everything to the file.

        When this returns, everything written so far is readable by :class:`BagReader` even if
        the process is then killed (``kill -9``): it is in the OS, not in this process. Cheap
        when called once per episode; compression works per chunk, so flushing every few
        messages costs file size.

        Parameters
        ----------
        sync : bool
            Also ``os.fsync`` the file (survives power loss / OS crash too; ~ms).
        """
        self._check_open()
        self._writer.flush()
        if sync:
            os.fsync(self._file.fileno())
        self._write_bag_metadata(sync)

    def bag_metadata(self) -> dict:
        """What metadata.yaml says of the messages written so far (:func:`rosbag2_metadata`)."""
        topics = [{"name": t, "type": i["type"], "qos": i["qos"], "type_hash": i["type_hash"],
                   "count": self._topic_counts.get(t, 0)} for t, i in self._topic_info.items()]
        return rosbag2_metadata(self.file_path.name, topics, start_ns=self._t0,
                                end_ns=self._t1, custom_data=self._custom_data)

    def _write_bag_metadata(self, sync: bool = False) -> None:
        """Rewrite metadata.yaml of a folder bag (after the MCAP bytes it describes are in the
        file: it never claims more than the file holds)."""
        if self.folder is not None:
            _write_metadata_file(self.folder, self.bag_metadata(), sync)

    def close(self) -> None:
        """Write the last chunk, the summary (with the Statistics record) and the footer, then
        close the file. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
            self._file.flush()
            try:
                os.fsync(self._file.fileno())
            except OSError:   # pragma: no cover - e.g. a file system without fsync
                pass
        finally:
            self._file.close()
        self._write_bag_metadata(sync=True)

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"{self.path}: writer is closed")

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<BagWriter {str(self.path)!r} {state}, {self._count} messages>"


# ============================================================================================
# Reading
# ============================================================================================
class BagMessage(NamedTuple):
    """One message: ``topic, msg_type, log_time_ns, message`` (a 4-tuple)."""
    topic: str
    msg_type: str
    log_time_ns: int
    message: Any


class _Damage(Exception):
    """Internal: the file is invalid from ``offset`` on."""

    def __init__(self, offset: int, why: str):
        super().__init__(f"at byte {offset}: {why}")
        self.offset = offset
        self.why = why


class _Cut(Exception):
    """Internal: a read would run past the end of the readable range."""
class _Bounded:
    """A read-only view of ``[pos, end)`` of an open binary file for mcap's readers.

    ``read(n)`` returns exactly ``n`` bytes or raises :class:`_Cut` *before* reading when
    fewer are left. mcap's ``ReadDataStream`` accepts short reads silently (it raises only on
    an empty one), and would allocate a corrupt length's worth of bytes; this view makes every
    record that is cut short fail where it is, and tells where the reader stands
    (:attr:`pos`): after each record mcap's StreamReader yields, the end of that record."""

    __slots__ = ("f", "pos", "end")

    def __init__(self, f, pos: int, end: int):
        self.f, self.pos, self.end = f, pos, end
        f.seek(pos)

    def read(self, n: int = -1) -> bytes:
        if n is None or n < 0:
            n = self.end - self.pos
        if n > self.end - self.pos:
            raise _Cut(n)
        data = self.f.read(n)
        self.pos += len(data)
        if len(data) != n:   # pragma: no cover - the file shrank while being read
            raise _Cut(n)
        return data


def _records(f, start: int, end: int, *, skip_magic: bool = True, validate: bool = False):
    """mcap's StreamReader over ``[start, end)`` of ``f``: ``(view, iterator of typed
    records)``; chunks come as :class:`mcap.records.Chunk` (not broken up). ``validate``
    (from the file's start, with the magic): the reader checks the data section's CRC when it
    reaches DataEnd."""
    view = _Bounded(f, start, end)
    reader = _StreamReader(view, skip_magic=skip_magic, emit_chunks=True, validate_crcs=validate,
                           record_size_limit=None)   # the view bounds every read
    return view, reader.records


def _opname_at(f, offset: int, size: int) -> str:
    """Name of the record type whose opcode byte is at ``offset`` (for messages)."""
    if offset >= size:
        return "record"
    f.seek(offset)
    op = f.read(1)[0]
    try:
        return _Opcode(op).name.title().replace("_", "") + " record"
    except ValueError:
        return f"record with unknown opcode 0x{op:02x}"


def _why(exc: BaseException) -> str:
    """What a reading error of mcap (or its decompressors) says, for the damage report."""
    if isinstance(exc, _CRCError):
        return f"{type(exc.record).__name__} CRC mismatch ({exc})"
    if isinstance(exc, _RecordTooLong):
        return f"record length beyond the end of the file ({exc})"
    return f"unreadable record ({type(exc).__name__}: {exc})"


#: what mcap's readers (and zstd/lz4 under them) raise on bytes that are not valid MCAP
_READ_ERRORS = (_McapError, struct.error, ValueError, UnicodeDecodeError, KeyError,
                IndexError, OverflowError)


def _chunk_records(chunk, offset: int) -> list:
    """The records of a chunk, decompressed and CRC-checked by mcap (``breakup_chunk``)."""
    try:
        return _breakup_chunk(chunk, validate_crc=True)
    except _Cut:
        raise _Damage(offset, "a record inside the chunk runs past the chunk's end") from None
    except _READ_ERRORS as exc:
        if isinstance(exc, _CRCError):
            raise _Damage(offset, "chunk CRC mismatch") from None
        if isinstance(exc, _UnsupportedCompression):
            raise BagError(f"reading {chunk.compression} chunks needs a package: {exc}") from None
        raise _Damage(offset, f"chunk does not decompress or parse ({type(exc).__name__}: "
                              f"{exc})") from None
    except Exception as exc:   # zstd / lz4 errors on corrupt data  # noqa: BLE001
        raise _Damage(offset, f"chunk does not decompress ({type(exc).__name__}: {exc})") from None


@dataclass
class _Topic:
    topic: str
    schema_id: int
    message_encoding: str
    metadata: dict[str, str]


class BagReader:
    """Reads a bag written by :class:`BagWriter` (or any ``ros2`` profile MCAP file), complete
    or cut short. The records are read by the ``mcap`` package (``StreamReader``,
    ``breakup_chunk`` with CRC checks, ``SeekingReader`` for the summary); messages are decoded
    by ``mcap_ros2``.

    On a complete file (footer and summary present and consistent) the topics, counts and
    metadata come from the summary and the metadata index; nothing is decompressed until
    messages are asked for. Otherwise (writer killed, still writing, truncated copy) every
    record is read and checked up to the first damage, and only what lies before it is ever
    returned (see the module docstring for what that is).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.mcap`` file, or a rosbag2 bag folder (its file: :func:`bag_file`).
    verify : bool
        Check every chunk (decompress, size, CRC) and the data section's CRC at open even when
        the file looks complete; a damaged chunk then ends the readable part instead of
        raising later.

    Attributes
    ----------
    path : pathlib.Path
        The ``.mcap`` file read.
    bag_path : pathlib.Path
        The path as given (the folder, for a folder bag).
    folder : pathlib.Path or None
        The bag folder, None for a bare file.
    bag_info : dict or None
        The folder's metadata.yaml (``rosbag2_bagfile_information``), None without one.
    complete : bool
        The file has its DataEnd, summary and footer, and nothing in it was found damaged.
    damage : str or None
        What is wrong with the file and where (None when complete).
    profile, library : str
        From the MCAP header ("" when the header itself is missing).

    Raises
    ------
    BagError
        Not an MCAP file; not a ROS 2 bag (profile other than ``ros2``).
    FileNotFoundError
    """

    def __init__(self, path: str | os.PathLike, *, verify: bool = False):
        self.bag_path = Path(path)
        self.path = bag_file(self.bag_path)
        self.folder = self.bag_path if self.bag_path.is_dir() else None
        self.bag_info = read_bag_metadata(self.folder) if self.folder is not None else None
        self.complete = False
        self.damage: str | None = None
        self.profile = ""
        self.library = ""
        self._schemas: dict[int, tuple[str, str, bytes]] = {}     # id -> name, encoding, data
        self._channels: dict[int, _Topic] = {}
        self._counts: dict[int, int] = {}
        self._metadata: list[tuple[str, dict[str, str]]] = []
        #: a complete file's metadata index (name, offset, length) in file order: its records are
        #: read when asked for, by name (a learner's bag holds a large optimizer state per episode)
        self._metadata_index: list[tuple[str, int, int]] | None = None
        self._metadata_read: dict[str | None, list[tuple[str, dict[str, str]]]] = {}
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._chunk_count = 0
        self._data_start = 0
        self._data_end = 0
        self._decoders: dict[int, Any] = {}
        self._factory = _DecoderFactory()
        #: a complete file's chunk index (start offset, length) and metadata index ((name,
        #: offset) in file order), from its summary; empty when it was scanned
        self._chunk_index: list[tuple[int, int]] = []
        self._metadata_offsets: list[tuple[str, int]] = []
        with open(self.path, "rb") as f:
            self._size = os.fstat(f.fileno()).st_size
            self._open(f, verify)

    # -- opening -------------------------------------------------------------------------------
    def _open(self, f, verify: bool) -> None:
        head = f.read(8)
        if head != _MAGIC:
            if _MAGIC.startswith(head):
                self.damage = ("the file is empty" if not head else
                               f"the file ends after {len(head)} of the 8 bytes of MCAP magic")
                return
            raise BagError(f"{self.path}: not an MCAP file (it starts with {head!r}, not the "
                           "MCAP magic)")
        view, records = _records(f, 8, self._size, skip_magic=True)
        try:
            header = next(records)
        except (_Cut, StopIteration):
            self.damage = "at byte 8: the file ends inside the Header record"
            return
        except _READ_ERRORS as exc:
            raise BagError(f"{self.path}: not an MCAP file (unreadable Header: {exc})") from None
        if not isinstance(header, _McapHeader):
            raise BagError(f"{self.path}: not an MCAP file (first record is "
                           f"{type(header).__name__}, not Header)")
        self.profile, self.library = header.profile, header.library
        if self.profile != PROFILE:
            raise BagError(f"{self.path}: MCAP profile is {self.profile!r}, not 'ros2': not a "
                           "ROS 2 bag")
        self._data_start = self._data_end = view.pos
        note = None
        if not verify:
            try:
                if self._open_summary(f):
                    self.complete = True
                    return
            except _Damage as exc:
                note = f"summary unusable ({exc})"
            self._reset()
        self._scan(f, note)

    def _reset(self) -> None:
        self._chunk_index, self._metadata_offsets = [], []
        self._metadata_index, self._metadata_read = None, {}
        self._schemas.clear()
        self._channels.clear()
        self._counts.clear()
        self._metadata.clear()
        self._start_ns = self._end_ns = None
        self._chunk_count = 0
        self._data_end = self._data_start

    def _open_summary(self, f) -> bool:
        """Use footer + summary (mcap's SeekingReader); False when the file has none (then it
        is scanned)."""
        size = self._size
        footer_at = size - _FOOTER_SIZE - len(_MAGIC)
        if footer_at < self._data_start:
            return False
        f.seek(size - len(_MAGIC))
        if f.read(len(_MAGIC)) != _MAGIC:
            return False
        try:
            view, records = _records(f, footer_at, size - len(_MAGIC), skip_magic=True)
            footer = next(records)
        except (_Cut, StopIteration, *_READ_ERRORS):
            return False
        if not isinstance(footer, _McapFooter) or view.pos != size - len(_MAGIC):
            return False
        if footer.summary_start == 0:
            return False
        if not self._data_start <= footer.summary_start <= footer_at:
            raise _Damage(footer_at, "footer points outside the file")
        if footer.summary_crc:
            f.seek(footer.summary_start)
            summary_bytes = f.read(footer_at - footer.summary_start)
            rb = _RecordBuilder()
            _McapFooter(footer.summary_start, footer.summary_offset_start, 0).write(rb)
            if zlib.crc32(rb.end()[:-4], zlib.crc32(summary_bytes)) != footer.summary_crc:
                raise _Damage(footer.summary_start, "summary CRC mismatch")
        try:
            f.seek(0)
            reader = _SeekingReader(f)
            summary = reader.get_summary()
        except (_Cut, *_READ_ERRORS) as exc:
            raise _Damage(footer.summary_start, f"summary unreadable ({exc})") from None
        if summary is None or summary.statistics is None:
            return False   # no Statistics: count by scanning
        stats = summary.statistics
        for sid, s in summary.schemas.items():
            self._schemas[sid] = (s.name, s.encoding, bytes(s.data))
        for cid, ch in summary.channels.items():
            self._channels[cid] = _Topic(ch.topic, ch.schema_id, ch.message_encoding,
                                         dict(ch.metadata))
        self._counts = dict(stats.channel_message_counts)
        if sum(self._counts.values()) != stats.message_count:
            raise _Damage(footer.summary_start, "Statistics message counts do not add up")
        self._chunk_count = stats.chunk_count
        if stats.message_count:
            self._start_ns, self._end_ns = stats.message_start_time, stats.message_end_time
        self._data_end = footer.summary_start
        if len(summary.metadata_indexes) == stats.metadata_count:
            # the metadata records through their index, read when asked for (chunks are not read)
            index = sorted(((m.name, m.offset, m.length) for m in summary.metadata_indexes), key=lambda x: x[1])
            if any(not (self._data_start <= off and off + length <= footer.summary_start) for _, off, length in index):
                raise _Damage(footer.summary_start, "metadata index points outside the data section")
            self._metadata_index = index
            if len(summary.chunk_indexes) == stats.chunk_count:
                self._chunk_index = sorted((c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes)
                self._metadata_offsets = sorted(((m.name, m.offset) for m in summary.metadata_indexes),
                                                key=lambda x: x[1])
            return True
        # no (complete) metadata index: walk the data section's top-level records
        view, records = _records(f, self._data_start, footer.summary_start, skip_magic=True)
        try:
            for rec in records:
                if isinstance(rec, _McapMetadata):
                    self._metadata.append((rec.name, dict(rec.metadata)))
                elif isinstance(rec, _McapDataEnd) or view.pos >= footer.summary_start:
                    break
        except (_Cut, *_READ_ERRORS) as exc:
            raise _Damage(view.pos, f"data section unreadable ({exc})") from None
        return True

    def _scan(self, f, note: str | None) -> None:
        """Read and check every record up to the first damage (mcap's StreamReader, chunks
        broken up and CRC-checked by mcap, the data section's CRC checked at DataEnd)."""
        footer = data_end_seen = False
        view, records = _records(f, 0, self._size, skip_magic=False, validate=True)
        start = view.pos
        try:
            next(records)                   # the Header (read in _open)
            while True:
                start = view.pos
                try:
                    rec = next(records)
                except StopIteration:   # pragma: no cover - StreamReader stops at the footer
                    break
                except _Cut:
                    if start == self._size:
                        break               # a clean end between records: no summary
                    have = self._size - start
                    raise _Damage(start, f"{_opname_at(f, start, self._size)} is cut short: the "
                                         f"file ends {have} byte(s) into it") from None
                except _READ_ERRORS as exc:
                    raise _Damage(start, _why(exc)) from None
                end = view.pos
                if isinstance(rec, _McapFooter):
                    footer = True
                    f.seek(end)
                    if f.read(len(_MAGIC)) != _MAGIC:
                        raise _Damage(end, "the footer is not followed by the MCAP magic")
                    break
                if data_end_seen:           # summary section: the data is what counts
                    continue
                if isinstance(rec, _McapDataEnd):   # its CRC was checked by the StreamReader
                    data_end_seen = True
                    self._data_end = start
                    continue
                if isinstance(rec, _McapChunk):
                    self._commit(self._take_records(_chunk_records(rec, start), start))
                    self._chunk_count += 1
                elif isinstance(rec, (_McapMessage, _McapSchema, _McapChannel)):
                    self._commit(self._take_records([rec], start))
                elif isinstance(rec, _McapMetadata):
                    self._metadata.append((rec.name, dict(rec.metadata)))
                elif isinstance(rec, (_McapHeader, _McapFooter)):
                    raise _Damage(start, f"unexpected {type(rec).__name__} record")
                self._data_end = end
        except _Damage as exc:
            self.damage = str(exc)
        if self.damage is None and not footer:
            where = "DataEnd, summary and footer" if not data_end_seen else "summary/footer"
            self.damage = (f"at byte {self._size}: the file ends without its {where}: the "
                           "writer did not close it (killed, or still writing)")
        if self.damage is None and note is not None:
            self.damage = note
        if self.damage is not None:
            self.damage += (f"; recovered {self.message_count()} messages in "
                            f"{self._chunk_count} chunks and {len(self._metadata)} metadata "
                            f"records from bytes 0..{self._data_end} of {self._size}")
        self.complete = self.damage is None

    def _take_records(self, records: Iterable, off: int) -> list:
        """Check the records of one chunk (all or nothing); returns what to commit."""
        schemas, channels, counts = {}, {}, {}
        t0 = t1 = None
        for rec in records:
            if isinstance(rec, _McapMessage):
                cid, log = rec.channel_id, rec.log_time
                if cid not in self._channels and cid not in channels:
                    raise _Damage(off, f"message on unknown channel {cid}")
                counts[cid] = counts.get(cid, 0) + 1
                t0 = log if t0 is None or log < t0 else t0
                t1 = log if t1 is None or log > t1 else t1
            elif isinstance(rec, _McapSchema):
                schemas[rec.id] = (rec.name, rec.encoding, bytes(rec.data))
            elif isinstance(rec, _McapChannel):
                sid = rec.schema_id
                if sid and sid not in self._schemas and sid not in schemas:
                    raise _Damage(off, f"channel {rec.topic!r} refers to unknown schema {sid}")
                channels[rec.id] = _Topic(rec.topic, sid, rec.message_encoding,
                                          dict(rec.metadata))
        return [schemas, channels, counts, t0, t1]

    def _commit(self, pending: list) -> None:
        schemas, channels, counts, t0, t1 = pending
        self._schemas.update(schemas)
        self._channels.update(channels)
        for cid, n in counts.items():
            self._counts[cid] = self._counts.get(cid, 0) + n
        if t0 is not None:
            self._start_ns = t0 if self._start_ns is None else min(self._start_ns, t0)
            self._end_ns = t1 if self._end_ns is None else max(self._end_ns, t1)

    # -- summary information -------------------------------------------------------------------
    def _type_of(self, ch: _Topic) -> str:
        s = self._schemas.get(ch.schema_id)
        return s[0] if s else ""

    def topics(self) -> dict[str, str]:
        """``{topic: msg_type}`` of every topic in the (readable part of the) bag."""
        return {ch.topic: self._type_of(ch) for ch in self._channels.values()}

    def message_count(self, topic: str | None = None) -> int:
        """Messages in the readable part of the bag, of ``topic`` or all (0 for an unknown
        topic)."""
        if topic is None:
            return sum(self._counts.values())
        return sum(n for cid, n in self._counts.items()
                   if cid in self._channels and self._channels[cid].topic == topic)

    def require_topics(self, topics: Iterable[str] | Mapping[str, str]) -> None:
        """Raise :class:`BagError` naming every topic of ``topics`` that the bag lacks (and,
        for a ``{topic: msg_type}`` mapping, every topic of another type)."""
        if isinstance(topics, str):
            topics = [topics]
        have = self.topics()
        wanted = dict(topics) if isinstance(topics, Mapping) else {t: None for t in topics}
        missing = [t for t in wanted if t not in have]
        wrong = [f"{t!r} is {have[t]}, expected {ty}" for t, ty in wanted.items()
                 if ty is not None and t in have and have[t] != ty]
        if missing or wrong:
            parts = []
            if missing:
                parts.append("missing topic(s) " + ", ".join(repr(t) for t in missing))
            if wrong:
                parts.append("; ".join(wrong))
            has = ", ".join(f"{t!r} [{ty}]" for t, ty in sorted(have.items())) or "none"
            extra = f" (bag damaged: {self.damage})" if self.damage else ""
            raise BagError(f"{self.path}: " + "; ".join(parts) + f". The bag has: {has}{extra}")

    def metadata(self, name: str | None = None) -> list[tuple[str, dict[str, str]]]:
        """Metadata records in file order, ``[(name, {key: value}), ...]``, optionally only
        those called ``name`` (on a complete file only those are read, by the metadata index)."""
        if self._metadata_index is None:
            return [(n, dict(v)) for n, v in self._metadata if name is None or n == name]
        if name not in self._metadata_read:
            wanted = [(off, length) for n, off, length in self._metadata_index if name is None or n == name]
            out = []
            with open(self.path, "rb") as f:
                for off, length in wanted:
                    try:
                        _, records = _records(f, off, off + length, skip_magic=True)
                        rec = next(records)
                    except (_Cut, StopIteration, *_READ_ERRORS) as exc:
                        raise BagError(f"{self.path}: damaged at byte {off}: the metadata record there is "
                                       f"unreadable ({exc}); BagReader(path, verify=True) reads around it") from None
                    if not isinstance(rec, _McapMetadata):
                        raise BagError(f"{self.path}: damaged at byte {off}: the metadata index points at a "
                                       f"{type(rec).__name__}")
                    out.append((rec.name, dict(rec.metadata)))
            self._metadata_read[name] = out
        return [(n, dict(v)) for n, v in self._metadata_read[name]]

    @property
    def start_ns(self) -> int | None:
        """Earliest log time (ns) in the readable part, None without messages."""
        return self._start_ns

    @property
    def end_ns(self) -> int | None:
        """Latest log time (ns) in the readable part, None without messages."""
        return self._end_ns

    @property
    def chunk_count(self) -> int:
        """Chunks in the readable part."""
        return self._chunk_count

    def _folder_topic(self, topic: str) -> dict:
        info = self.bag_info or {}
        for entry in info.get("topics_with_message_count") or []:
            meta = entry.get("topic_metadata") if isinstance(entry, dict) else None
            if isinstance(meta, dict) and meta.get("name") == topic:
                return meta
        return {}

    def qos_profiles(self, topic: str) -> list[dict]:
        """The offered QoS profiles recorded for ``topic`` (:func:`qos_profile` dicts): from the
        channel's ``offered_qos_profiles``, else the folder's metadata.yaml; ``[]`` when the
        bag does not say (bags written before QoS was recorded) or it does not parse."""
        for ch in self._channels.values():
            if ch.topic == topic and ch.metadata.get(QOS_KEY):
                try:
                    return parse_qos_yaml(ch.metadata[QOS_KEY])
                except ValueError:
                    break
        try:
            return parse_qos_yaml(self._folder_topic(topic).get(QOS_KEY))
        except ValueError:
            return []

    def type_hash(self, topic: str) -> str:
        """The ``RIHS01_...`` type hash recorded for ``topic`` (``""`` when not recorded)."""
        for ch in self._channels.values():
            if ch.topic == topic and ch.metadata.get(TYPE_HASH_KEY):
                return ch.metadata[TYPE_HASH_KEY]
        return str(self._folder_topic(topic).get("type_description_hash") or "")

    def definition(self, msg_type: str) -> str:
        """The schema text stored in the bag for ``msg_type`` (KeyError if absent)."""
        for name, _enc, data in self._schemas.values():
            if name == msg_type:
                return data.decode("utf-8")
        raise KeyError(msg_type)

    # -- messages ------------------------------------------------------------------------------
    def _decoder(self, cid: int):
        dec = self._decoders.get(cid)
        if dec is None:
            ch = self._channels[cid]
            s = self._schemas.get(ch.schema_id)
            dec = None
            if s is not None:
                dec = self._factory.decoder_for(
                    ch.message_encoding, _McapSchema(id=ch.schema_id, name=s[0], encoding=s[1],
                                                     data=s[2]))
            if dec is None:
                raise BagError(f"{self.path}: cannot decode topic {ch.topic!r} (message "
                               f"encoding {ch.message_encoding!r}, schema "
                               f"{s[1] if s else None!r}); use raw_messages()")
            self._decoders[cid] = dec
        return dec

    def _iterate(self, topics, start_ns, end_ns, *, decode: bool, metadata: bool,
                 chunk_ends: bool = False) -> Iterator[tuple]:
        if isinstance(topics, str):
            topics = [topics]
        wanted = None
        if topics is not None:
            names = set(topics)
            wanted = {cid for cid, ch in self._channels.items() if ch.topic in names}
        lo = 0 if start_ns is None else int(start_ns)
        hi = _U64 + 1 if end_ns is None else int(end_ns)
        channels = self._channels
        types = {cid: self._type_of(ch) for cid, ch in channels.items()}
        end = self._data_end
        with open(self.path, "rb") as f:
            view, records = _records(f, self._data_start, end, skip_magic=True)
            start = view.pos
            try:
                while start < end:
                    try:
                        rec = next(records)
                    except _Cut:
                        raise _Damage(start, f"{_opname_at(f, start, self._size)} is cut "
                                             "short") from None
                    except _READ_ERRORS as exc:
                        raise _Damage(start, _why(exc)) from None
                    if isinstance(rec, _McapChunk):
                        # metadata records are never inside chunks: skip by time
                        if not (rec.message_end_time < lo or rec.message_start_time >= hi):
                            for m in _chunk_records(rec, start):
                                if not isinstance(m, _McapMessage):
                                    continue
                                cid, log = m.channel_id, m.log_time
                                if ((wanted is not None and cid not in wanted)
                                        or not lo <= log < hi):
                                    continue
                                ch = channels.get(cid)
                                if ch is None:
                                    raise _Damage(start, f"message on unknown channel {cid}")
                                yield ("message", ch.topic, types[cid], log, m.publish_time,
                                       self._decoder(cid)(m.data) if decode else m.data)
                        if chunk_ends:
                            yield ("chunk_end",)
                    elif isinstance(rec, _McapMessage):
                        cid, log = rec.channel_id, rec.log_time
                        if (wanted is None or cid in wanted) and lo <= log < hi:
                            ch = channels[cid]
                            yield ("message", ch.topic, types[cid], log, rec.publish_time,
                                   self._decoder(cid)(rec.data) if decode else rec.data)
                    elif isinstance(rec, _McapMetadata) and metadata:
                        yield ("metadata", rec.name, dict(rec.metadata))
                    elif isinstance(rec, _McapDataEnd):
                        break
                    start = view.pos
            except _Damage as exc:
                raise BagError(f"{self.path}: damaged {exc}; BagReader(path, verify=True) "
                               "reads everything before it, repair() rewrites it") from None

    def messages(self, topics: Iterable[str] | str | None = None, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[BagMessage]:
        """Decoded messages in file order (the order they were written in).

        Parameters
        ----------
        topics : iterable of str or str, optional
            Only these topics (topics the bag lacks yield nothing: see
            :meth:`require_topics`).
        start_ns, end_ns : int, optional
            Only log times in ``[start_ns, end_ns)``.

        Yields
        ------
        BagMessage
            ``(topic, msg_type, log_time_ns, message)``; the message is decoded with
            mcap_ros2's ``DecoderFactory``: an object with the fields as attributes (arrays of
            numbers as lists, nested messages as objects).
        """
        for ev in self._iterate(topics, start_ns, end_ns, decode=True, metadata=False):
            yield BagMessage(ev[1], ev[2], ev[3], ev[5])

    def raw_messages(self, topics: Iterable[str] | str | None = None,
                     start_ns: int | None = None,
                     end_ns: int | None = None) -> Iterator[BagMessage]:
        """As :meth:`messages`, with the CDR bytes instead of the decoded message."""
        for ev in self._iterate(topics, start_ns, end_ns, decode=False, metadata=False):
            yield BagMessage(ev[1], ev[2], ev[3], ev[5])

    def entries(self, *, decode: bool = False, topics: Iterable[str] | str | None = None,
                start_ns: int | None = None, end_ns: int | None = None) -> Iterator[tuple]:
        """Everything readable in file order: ``("metadata", name, values)`` and
        ``("message", topic, msg_type, log_time_ns, publish_time_ns, data)`` tuples.

        Use it to tell which messages belong to which episode, e.g. the messages after the last
        ``"episode"`` record of a cut bag are the episode that was in progress.

        Parameters
        ----------
        decode : bool
            Decode the messages (mcap_ros2) instead of giving the CDR bytes.
        topics : iterable of str or str, optional
            Only messages of these topics (every metadata record is still given).
        start_ns, end_ns : int, optional
            Only messages with log times in ``[start_ns, end_ns)``; chunks wholly outside
            are not decompressed. Every metadata record is still given.
        """
        for ev in self._iterate(topics, start_ns, end_ns, decode=decode, metadata=True):
            yield ev

    # -- by the summary's indexes --------------------------------------------------------------
    @property
    def indexed(self) -> bool:
        """A complete file whose summary indexes every chunk and metadata record: parts of it
        are read by seeking (:meth:`between_metadata`), nothing else decompressed."""
        return self.complete and bool(self._chunk_index) and bool(self._metadata_offsets)

    def metadata_offsets(self, name: str | None = None) -> list[int]:
        """File offsets of the metadata records (named ``name``), in file order ([] unless
        :attr:`indexed`)."""
        return [off for n, off in self._metadata_offsets if name is None or n == name]

    def between_metadata(self, lo_offset: int, hi_offset: int, *, topics: Iterable[str] | str | None = None,
                         decode: bool = False, on_damage: Callable[[str], None] | None = None) -> Iterator[tuple]:
        """The messages of the chunks that lie between two file offsets (e.g. two metadata
        records: one episode of a learner's bag), in file order, as ``("message", topic,
        msg_type, log_time_ns, publish_time_ns, data)`` - read by seeking to each chunk, which
        is decompressed and CRC-checked as it is read. A damaged chunk is skipped and named to
        ``on_damage(text)`` (default: BagError). Needs :attr:`indexed`."""
        if not self.indexed:
            raise BagError(f"{self.path}: no chunk index to read by (use entries())")
        if isinstance(topics, str):
            topics = [topics]
        names = None if topics is None else set(topics)
        types = {cid: self._type_of(ch) for cid, ch in self._channels.items()}
        with open(self.path, "rb") as f:
            for start, length in self._chunk_index:
                if not lo_offset < start < hi_offset:
                    continue
                try:
                    view, records = _records(f, start, start + length, skip_magic=True)
                    try:
                        chunk = next(records)
                    except (_Cut, StopIteration):
                        raise _Damage(start, "the chunk is cut short") from None
                    except _READ_ERRORS as exc:
                        raise _Damage(start, _why(exc)) from None
                    if not isinstance(chunk, _McapChunk):
                        raise _Damage(start, f"the chunk index points at a {type(chunk).__name__}")
                    found = []
                    for m in _chunk_records(chunk, start):
                        if not isinstance(m, _McapMessage):
                            continue
                        ch = self._channels.get(m.channel_id)
                        if ch is None:
                            raise _Damage(start, f"message on unknown channel {m.channel_id}")
                        if names is None or ch.topic in names:
                            found.append((ch, m))
                except _Damage as exc:
                    if on_damage is None:
                        raise BagError(f"{self.path}: damaged {exc}") from None
                    on_damage(f"damaged {exc}: its messages skipped")
                    continue
                for ch, m in found:
                    yield ("message", ch.topic, types[m.channel_id], m.log_time, m.publish_time,
                           self._decoder(m.channel_id)(m.data) if decode else m.data)

    # -- misc ----------------------------------------------------------------------------------
    def close(self) -> None:
        """Nothing to release (each iteration opens the file itself); for symmetry."""

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "complete" if self.complete else f"damaged: {self.damage}"
        return (f"<BagReader {str(self.path)!r} {len(self._channels)} topics, "
                f"{self.message_count()} messages, {state}>")


# ============================================================================================
# Repair
# ============================================================================================
@dataclass
class RepairReport:
    """What :func:`repair` did.

    Attributes
    ----------
    src, dst : pathlib.Path
    was_complete : bool
        The source needed no repair.
    damage : str or None
        The source's damage (:attr:`BagReader.damage`).
    messages, metadata_records, chunks : int
        Written to ``dst`` (``metadata_records`` without the added ``"repair"`` record).
    dropped_messages : int
        Recovered messages left out because of ``cut_after_last``.
    bytes_used, bytes_total : int
        The readable part of the source and its size.
    """
    src: Path
    dst: Path
    was_complete: bool
    damage: str | None
    messages: int
    metadata_records: int
    chunks: int
    dropped_messages: int
    bytes_used: int
    bytes_total: int

    def __str__(self) -> str:
        state = "was complete" if self.was_complete else f"was damaged ({self.damage})"
        dropped = (f", dropped {self.dropped_messages} messages after the cut"
                   if self.dropped_messages else "")
        return (f"repair {self.src} -> {self.dst}: source {state}; wrote {self.messages} "
                f"messages, {self.metadata_records} metadata records in {self.chunks} "
                f"chunks{dropped}; used bytes 0..{self.bytes_used} of {self.bytes_total}")


def repair(src: str | os.PathLike, dst: str | os.PathLike, *, compression: str | None = "zstd",
           cut_after_last: str | None = None) -> RepairReport:
    """Rewrite a bag, damaged or not, into a complete one.

    Everything :class:`BagReader` recovers from ``src`` (read with ``verify=True``) is written
    to ``dst`` in the same file order: messages (raw CDR, same times, same chunk boundaries),
    metadata records (the ``"bag"`` one included), the schemas as stored in ``src``, channel
    metadata; then a metadata record ``"repair"`` (source, damage, counts), the summary and the
    footer. ``dst`` is written under a temporary name and renamed when complete.

    Parameters
    ----------
    src, dst : str or os.PathLike
        Must differ. Each a ``.mcap`` file or a bag folder (as for :class:`BagWriter`: a
        ``dst`` not ending in ``.mcap`` is written as a bag folder, with its metadata.yaml,
        and must not exist or be empty). A folder ``src`` is read through its ``.mcap`` file.
    compression : {"zstd", "lz4", None}
    cut_after_last : str, optional
        Drop every message after the last metadata record of this name (e.g. ``"episode"``:
        keep only the episodes that were committed; the partial one is dropped).

    Returns
    -------
    RepairReport

    Raises
    ------
    BagError
        ``src`` is not a ROS 2 MCAP file, or has schemas that are not ``ros2msg``.
    ValueError
        ``src`` and ``dst`` are the same file.
    """
    src, dst = Path(src), Path(dst)
    if dst.exists() and src.resolve() == dst.resolve():
        raise ValueError("repair() needs a destination other than the source")
    to_folder = dst.suffix != ".mcap"
    if to_folder and dst.exists() and (not dst.is_dir() or any(dst.iterdir())):
        raise BagError(f"{dst}: exists and is not an empty folder; repair() writes a new bag")
    r = BagReader(src, verify=True)
    defs: dict[str, str] = {}
    for name, enc, data in r._schemas.values():
        if enc != SCHEMA_ENCODING:
            raise BagError(f"{src}: schema {name!r} has encoding {enc!r}; repair() handles "
                           f"{SCHEMA_ENCODING!r} only")
        defs[name] = data.decode("utf-8")

    def events():
        return r._iterate(None, None, None, decode=False, metadata=True, chunk_ends=True)

    limit = None                       # events to copy (None: all)
    if cut_after_last is not None:     # first pass: find the last marker (streaming)
        limit = 0
        for i, ev in enumerate(events()):
            if ev[0] == "metadata" and ev[1] == cut_after_last:
                limit = i + 1
    tmp = dst.with_name(dst.name + ".partial")
    if to_folder and tmp.is_dir():          # left by an interrupted repair
        for leftover in tmp.iterdir():
            leftover.unlink()
    n_msg = n_meta = dropped = 0
    try:
        with BagWriter(tmp, compression=compression, metadata=None, definitions=defs,
                       file_name=f"{dst.name}_0.mcap" if to_folder else None,
                       folder=to_folder) as w:
            if to_folder:                   # metadata.yaml's custom_data: the "bag" record
                bag_records = r.metadata("bag")
                w._custom_data = dict(bag_records[0][1]) if bag_records else {}
            meta_by_topic = {ch.topic: ch.metadata for ch in r._channels.values()}
            for i, ev in enumerate(events()):
                kind = ev[0]
                if limit is not None and i >= limit:
                    dropped += kind == "message"
                    continue
                if kind == "message":
                    _, topic, msg_type, log, pub, data = ev
                    if topic not in w._channels:
                        w._register(topic, msg_type, meta_by_topic.get(topic))
                    w.write(topic, msg_type, data, log, pub)
                    n_msg += 1
                elif kind == "metadata":
                    if to_folder and ev[1] == "rosbag2":
                        continue            # the new folder bag writes its own
                    w.write_metadata(ev[1], ev[2])
                    n_meta += 1
                else:
                    w.flush()
            w.write_metadata("repair", {
                "source": str(src), "source_complete": str(r.complete).lower(),
                "damage": r.damage or "", "messages": str(n_msg),
                "dropped_messages": str(dropped)})
        chunks = BagReader(tmp).chunk_count
        if to_folder and dst.is_dir():
            dst.rmdir()                     # empty (checked above)
        os.replace(tmp, dst)
    except BaseException:
        try:
            if tmp.is_dir():
                for leftover in tmp.iterdir():
                    leftover.unlink()
                tmp.rmdir()
            else:
                tmp.unlink()
        except OSError:
            pass
        raise
    return RepairReport(src=src, dst=dst, was_complete=r.complete, damage=r.damage,
                        messages=n_msg, metadata_records=n_meta, chunks=chunks,
                        dropped_messages=dropped, bytes_used=r._data_end, bytes_total=r._size)


def reindex(folder: str | os.PathLike) -> dict:
    """Rewrite ``folder/metadata.yaml`` from what its ``.mcap`` file holds (the readable part:
    a killed or cut bag too), like ``ros2 bag reindex``: the topics with their counts, QoS
    profiles and type hashes from the channels, the time range, the ``"bag"`` record as
    ``custom_data``. Returns the metadata written (:func:`rosbag2_metadata`).

    Raises
    ------
    BagError
        ``folder`` is not a folder, or holds no single ``.mcap`` file.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise BagError(f"{folder}: not a folder; reindex() rewrites a bag folder's "
                       f"{METADATA_FILE}")
    r = BagReader(folder)
    topics, seen = [], set()
    for ch in r._channels.values():
        if ch.topic in seen:
            continue
        seen.add(ch.topic)
        topics.append({"name": ch.topic, "type": r._type_of(ch), "qos": r.qos_profiles(ch.topic),
                       "type_hash": r.type_hash(ch.topic), "count": r.message_count(ch.topic)})
    bag = r.metadata("bag")
    content = rosbag2_metadata(r.path.name, topics, start_ns=r.start_ns, end_ns=r.end_ns,
                               custom_data=dict(bag[0][1]) if bag else None)
    _write_metadata_file(folder, content, sync=True)
    return content
