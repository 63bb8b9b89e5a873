"""Stanford PLY, in its ascii, binary_little_endian and binary_big_endian forms.

The header is parsed in full: any elements, in any order, with any scalar and
list properties.  The mesh is taken from the ``vertex`` element (properties
``x``, ``y``, ``z``, of any numeric type; others ignored) and the ``face``
element (list property ``vertex_indices`` or ``vertex_index``, any count and
index types); every other element is skipped, list properties included.
Polygons are split into triangle fans.

Binary data is parsed with numpy structured dtypes when every list of an
element has the length of its first record (the usual all-triangle case), and
record by record otherwise.  The writer writes binary little endian: double
``x y z`` and ``uchar`` / ``int`` face lists.
"""

from __future__ import annotations

import logging
import struct
from dataclasses import dataclass

import numpy as np

from ..errors import MeshFormatError
from ..mesh import FaceMesh
from ._atomic import atomic_write
from ._reading import check_polygon_sizes, fan_triangulate, make_mesh, read_bytes, show, to_floats
from ._writing import writable_mesh

__all__ = ["read_ply", "write_ply"]

logger = logging.getLogger(__name__)

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_FACE_LISTS = ("vertex_indices", "vertex_index")


@dataclass(frozen=True)
class _Property:
    name: str
    dtype: np.dtype  # of the value, or of the list items
    count_dtype: np.dtype | None = None  # of the list length; None for a scalar


@dataclass(frozen=True)
class _Element:
    name: str
    count: int
    properties: tuple
    line: int

    def find(self, name):
        return next((p for p in self.properties if p.name == name), None)


def read_ply(path) -> FaceMesh:
    """Read a PLY file (ascii or binary, either byte order).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    mesh : FaceMesh
        ``V`` (n, 3) float64 and ``F`` (m, 3) int64, named ``str(path)``.

    Raises
    ------
    MeshFormatError
        On a malformed header, a missing ``vertex`` or ``face`` element or
        property, truncated data, a bad number, an index out of range, a NaN or
        infinite coordinate, or no faces.
    FileNotFoundError
        If ``path`` does not exist.
    """
    data = read_bytes(path)
    endian, elements, start = _parse_header(path, data)
    vertex = next((e for e in elements if e.name == "vertex"), None)
    face = next((e for e in elements if e.name == "face"), None)
    if vertex is None:
        raise MeshFormatError(path, "the header declares no 'vertex' element")
    missing = [c for c in "xyz" if vertex.find(c) is None or vertex.find(c).count_dtype is not None]
    if missing:
        have = ", ".join(p.name for p in vertex.properties) or "none"
        raise MeshFormatError(
            path, f"the vertex element has no scalar property {missing[0]!r} (it has: {have})",
            line=vertex.line,
        )
    if face is None:
        raise MeshFormatError(
            path, f"the file has no faces (no 'face' element, only {vertex.count} vertices)"
        )
    face_list = next((face.find(n) for n in _FACE_LISTS if face.find(n) is not None), None)
    if face_list is None or face_list.count_dtype is None:
        have = ", ".join(p.name for p in face.properties) or "none"
        raise MeshFormatError(
            path, f"the face element has no list property 'vertex_indices' (it has: {have})", line=face.line
        )
    wanted = {"vertex": ("x", "y", "z"), "face": (face_list.name,)}
    if endian is None:
        columns = _read_ascii(path, data, start, elements, wanted)
    else:
        columns = _read_binary(path, data, start, elements, wanted, endian)
    V = np.stack([columns["vertex"][c] for c in "xyz"], axis=1).astype(np.float64)
    counts, flat = columns["face"][face_list.name]
    if flat.dtype.kind == "f":
        if not np.all(np.isfinite(flat) & (flat == np.round(flat))):
            raise MeshFormatError(path, "face indices must be integers")
        if flat.size and np.abs(flat).max() >= 2**62:
            raise MeshFormatError(path, "a face index is too large")
    flat = flat.astype(np.int64)
    check_polygon_sizes(path, counts)
    F, polygon = fan_triangulate(counts, flat)
    return make_mesh(path, V, F, polygon=polygon)


def _parse_header(path, data: bytes):
    """Return (byte-order prefix or None for ascii, elements, offset of the data)."""
    if data[:16].split(b"\n", 1)[0].rstrip() != b"ply":
        raise MeshFormatError(path, "not a PLY file: it does not begin with a 'ply' line", line=1)
    pos, lineno = 0, 0
    endian, fmt_seen = None, False
    elements = []
    while True:
        newline = data.find(b"\n", pos)
        if newline < 0:
            raise MeshFormatError(path, "the header never ends (no 'end_header' line)")
        raw = data[pos:newline].rstrip(b"\r")
        pos, lineno = newline + 1, lineno + 1
        try:
            words = raw.decode("ascii").split()
        except UnicodeDecodeError as exc:
            raise MeshFormatError(path, "the header holds non-ASCII bytes", line=lineno) from exc
        if not words or lineno == 1 or words[0] in ("comment", "obj_info"):
            continue
        key = words[0]
        if key == "end_header":
            break
        if key == "format":
            if len(words) != 3 or words[1] not in _FORMATS:
                raise MeshFormatError(
                    path, f"unknown format line {raw.decode()!r}; expected 'format ascii|binary_little_endian"
                    "|binary_big_endian 1.0'", line=lineno
                )
            endian, fmt_seen = _FORMATS[words[1]], True
        elif key == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise MeshFormatError(
                    path, f"expected 'element <name> <count>', got {raw.decode()!r}", line=lineno
                )
            elements.append(_Element(words[1], int(words[2]), (), lineno))
        elif key == "property":
            if not elements:
                raise MeshFormatError(path, "a property comes before any element", line=lineno)
            prop = _parse_property(path, words, lineno)
            last = elements[-1]
            if last.find(prop.name) is not None:
                raise MeshFormatError(
                    path, f"element {last.name!r} declares property {prop.name!r} twice", line=lineno
                )
            elements[-1] = _Element(last.name, last.count, last.properties + (prop,), last.line)
        else:
            raise MeshFormatError(path, f"unknown header keyword {key!r}", line=lineno)
    if not fmt_seen:
        raise MeshFormatError(path, "the header has no 'format' line")
    return endian, elements, pos


def _parse_property(path, words, lineno) -> _Property:
    if len(words) == 3 and words[1] in _TYPES:
        return _Property(words[2], np.dtype(_TYPES[words[1]]))
    if len(words) == 5 and words[1] == "list" and words[2] in _TYPES and words[3] in _TYPES:
        if np.dtype(_TYPES[words[2]]).kind == "f":
            raise MeshFormatError(path, f"a list length cannot be of type {words[2]}", line=lineno)
        return _Property(words[4], np.dtype(_TYPES[words[3]]), np.dtype(_TYPES[words[2]]))
    raise MeshFormatError(
        path, f"expected 'property <type> <name>' or 'property list <type> <type> <name>', "
        f"got {' '.join(words)!r}", line=lineno
    )


# ---------------------------------------------------------------- binary


def _read_binary(path, data, start, elements, wanted, endian):
    """Parse every element in order; return ``{element: {property: values}}`` for ``wanted``.

    A scalar property gives an (n,) array; a list property a pair
    ``(counts (n,) int64, items (sum(counts),))``.
    """
    out = {}
    offset = start
    for element in elements:
        names = wanted.get(element.name, ())
        columns, offset = _binary_element(path, data, offset, element, names, endian)
        out.setdefault(element.name, columns)
    if offset < len(data):
        logger.debug("%s: %d bytes after the last element ignored", path, len(data) - offset)
    return out


def _binary_element(path, data, offset, element, names, endian):
    props = element.properties
    n = element.count
    if n == 0 or not props:
        return _empty_columns(element, names), offset
    if all(p.count_dtype is None for p in props):
        dtype = np.dtype([(f"p{i}", p.dtype.newbyteorder(endian)) for i, p in enumerate(props)])
        _check_room(path, data, offset, n * dtype.itemsize, element)
        records = np.frombuffer(data, dtype, n, offset)
        columns = {p.name: records[f"p{i}"] for i, p in enumerate(props) if p.name in names}
        return columns, offset + n * dtype.itemsize
    fixed = _fixed_layout(data, offset, props, endian)
    if fixed is not None:
        dtype, lengths = fixed
        if offset + n * dtype.itemsize <= len(data):
            records = np.frombuffer(data, dtype, n, offset)
            if all(np.all(records[f"c{i}"] == k) for i, k in lengths.items()):
                return _fixed_columns(records, props, lengths, names, n), offset + n * dtype.itemsize
    return _walk_records(path, data, offset, element, names, endian)


def _fixed_layout(data, offset, props, endian):
    """The record dtype if every list had the length it has in the first record, else None."""
    fields, lengths = [], {}
    pos = offset
    for i, p in enumerate(props):
        if p.count_dtype is None:
            fields.append((f"p{i}", p.dtype.newbyteorder(endian)))
            pos += p.dtype.itemsize
            continue
        count_dtype = p.count_dtype.newbyteorder(endian)
        if pos + count_dtype.itemsize > len(data):
            return None
        k = int(np.frombuffer(data, count_dtype, 1, pos)[0])
        pos += count_dtype.itemsize + k * p.dtype.itemsize
        if k < 0 or pos > len(data):
            return None
        fields.append((f"c{i}", count_dtype))
        if k:
            fields.append((f"p{i}", p.dtype.newbyteorder(endian), (k,)))
        lengths[i] = k
    return np.dtype(fields), lengths


def _fixed_columns(records, props, lengths, names, n):
    columns = {}
    for i, p in enumerate(props):
        if p.name not in names:
            continue
        if p.count_dtype is None:
            columns[p.name] = records[f"p{i}"]
        else:
            k = lengths[i]
            items = records[f"p{i}"].reshape(-1) if k else np.zeros(0, dtype=p.dtype)
            columns[p.name] = (np.full(n, k, dtype=np.int64), items)
    return columns


def _walk_records(path, data, offset, element, names, endian):
    """The general case: lists of varying length, read one record at a time."""
    props = element.properties
    plan = []
    for p in props:
        if p.count_dtype is None:
            plan.append((p, None, p.dtype.itemsize))
        else:
            plan.append((p, struct.Struct(endian + p.count_dtype.char), p.dtype.itemsize))
    starts = {p.name: [] for p in props if p.name in names}
    counts = {p.name: [] for p in props if p.name in names and p.count_dtype is not None}
    size = len(data)
    for record in range(element.count):
        for p, count_struct, item_size in plan:
            if count_struct is None:
                if p.name in starts:
                    starts[p.name].append(offset)
                offset += item_size
                continue
            try:
                (k,) = count_struct.unpack_from(data, offset)
            except struct.error as exc:
                raise _truncated(path, element, record, size) from exc
            if k < 0:
                raise MeshFormatError(
                    path, f"{element.name} {record}: list {p.name!r} has negative length {k}"
                )
            offset += count_struct.size
            if p.name in starts:
                starts[p.name].append(offset)
                counts[p.name].append(k)
            offset += k * item_size
        if offset > size:
            raise _truncated(path, element, record, size)
    raw = np.frombuffer(data, np.uint8)
    columns = {}
    for p in props:
        if p.name not in starts:
            continue
        dtype = p.dtype.newbyteorder(endian)
        where = np.array(starts[p.name], dtype=np.int64)
        if p.count_dtype is None:
            columns[p.name] = _gather(raw, where, dtype)
        else:
            k = np.array(counts[p.name], dtype=np.int64)
            first = np.cumsum(k) - k
            item = np.arange(k.sum(), dtype=np.int64) - np.repeat(first, k)
            columns[p.name] = (k, _gather(raw, np.repeat(where, k) + item * dtype.itemsize, dtype))
    return columns, offset


def _gather(raw: np.ndarray, offsets: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """Values of ``dtype`` found at byte ``offsets`` of ``raw``."""
    index = offsets[:, None] + np.arange(dtype.itemsize)
    return np.ascontiguousarray(raw[index]).view(dtype).reshape(-1)


def _check_room(path, data, offset, needed, element):
    if offset + needed > len(data):
        raise MeshFormatError(
            path,
            f"truncated: the {element.count} records of element {element.name!r} need {needed} bytes "
            f"from byte {offset}, but the file has only {len(data) - offset} left",
        )


def _truncated(path, element, record, size):
    return MeshFormatError(
        path, f"truncated: the file ({size} bytes) ends inside record {record} of element "
        f"{element.name!r} ({element.count} announced)"
    )


def _empty_columns(element, names):
    columns = {}
    for p in element.properties:
        if p.name in names:
            if p.count_dtype is None:
                columns[p.name] = np.zeros(element.count, dtype=p.dtype)
            else:
                columns[p.name] = (np.zeros(element.count, dtype=np.int64), np.zeros(0, dtype=p.dtype))
    return columns


# ---------------------------------------------------------------- ascii


def _read_ascii(path, data, start, elements, wanted):
    """Like :func:`_read_binary`, from the white-space separated numbers after the header."""
    tokens = data[start:].split()
    pos = 0
    out = {}
    for element in elements:
        names = wanted.get(element.name, ())
        columns, pos = _ascii_element(path, tokens, pos, element, names)
        out.setdefault(element.name, columns)
    return out


def _ascii_element(path, tokens, pos, element, names):
    props = element.properties
    n = element.count
    if n == 0 or not props:
        return _empty_columns(element, names), pos
    lengths = {}
    width = 0
    for i, p in enumerate(props):
        if p.count_dtype is None:
            width += 1
            continue
        k = _ascii_count(path, tokens, pos + width, element, 0)
        lengths[i] = k
        width += 1 + k
    end = pos + n * width
    if end <= len(tokens):
        table = to_floats(path, tokens[pos:end], f"element {element.name!r}").reshape(n, width)
        columns, col, consistent = {}, 0, True
        for i, p in enumerate(props):
            if p.count_dtype is None:
                if p.name in names:
                    columns[p.name] = table[:, col]
                col += 1
                continue
            k = lengths[i]
            if not np.all(table[:, col] == k):
                consistent = False
                break
            if p.name in names:
                columns[p.name] = (np.full(n, k, dtype=np.int64), table[:, col + 1:col + 1 + k].reshape(-1))
            col += 1 + k
        if consistent:
            return columns, end
    elif not lengths:
        raise _ascii_truncated(path, element, (len(tokens) - pos) // max(width, 1))
    return _ascii_walk(path, tokens, pos, element, names)


def _ascii_walk(path, tokens, pos, element, names):
    values = {p.name: [] for p in element.properties if p.name in names}
    counts = {p.name: [] for p in element.properties if p.name in names and p.count_dtype is not None}
    for record in range(element.count):
        for p in element.properties:
            if p.count_dtype is None:
                if pos >= len(tokens):
                    raise _ascii_truncated(path, element, record)
                if p.name in values:
                    values[p.name].append(tokens[pos])
                pos += 1
                continue
            k = _ascii_count(path, tokens, pos, element, record)
            if pos + 1 + k > len(tokens):
                raise _ascii_truncated(path, element, record)
            if p.name in values:
                values[p.name].extend(tokens[pos + 1:pos + 1 + k])
                counts[p.name].append(k)
            pos += 1 + k
    columns = {}
    for name, items in values.items():
        parsed = to_floats(path, items, f"element {element.name!r}, property {name!r}")
        columns[name] = (np.array(counts[name], dtype=np.int64), parsed) if name in counts else parsed
    return columns, pos


def _ascii_count(path, tokens, pos, element, record) -> int:
    if pos >= len(tokens):
        raise _ascii_truncated(path, element, record)
    try:
        k = int(tokens[pos])
    except ValueError:
        raise MeshFormatError(
            path, f"{element.name} {record}: list length {show(tokens[pos])} is not an integer"
        ) from None
    if k < 0:
        raise MeshFormatError(path, f"{element.name} {record}: negative list length {k}")
    return k


def _ascii_truncated(path, element, record):
    return MeshFormatError(
        path, f"truncated: the file ends inside record {record} of element {element.name!r} "
        f"({element.count} announced)"
    )


# ---------------------------------------------------------------- writing


def write_ply(path, mesh: FaceMesh) -> None:
    """Write ``mesh`` as a binary little-endian PLY file, atomically.

    Parameters
    ----------
    path : str or path-like
    mesh : FaceMesh
        ``V`` (n, 3) is written as ``double x y z``, ``F`` (m, 3) as a
        ``list uchar int vertex_indices`` property.
    """
    mesh = writable_mesh(path, mesh)
    if mesh.n_vertices > np.iinfo(np.int32).max:
        raise ValueError(f"{mesh.name}: {mesh.n_vertices} vertices do not fit the int indices of PLY")
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by tprl\n"
        f"element vertex {mesh.n_vertices}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {mesh.n_faces}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    faces = np.empty(mesh.n_faces, dtype=[("count", "u1"), ("indices", "<i4", (3,))])
    faces["count"] = 3
    faces["indices"] = mesh.F
    with atomic_write(path) as file:
        file.write(header.encode("ascii"))
        file.write(mesh.V.astype("<f8").tobytes())
        file.write(faces.tobytes())
