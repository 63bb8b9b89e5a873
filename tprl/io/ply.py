"""Stanford PLY, in its ascii, binary_little_endian and binary_big_endian forms.

The header is parsed in full: any elements, in any order, with any scalar and
list properties.  The mesh is taken from the ``vertex`` element (properties
``x``, ``y``, ``z``, of any numeric type; others ignored) and the ``face``
element (list property ``vertex_indices`` or ``vertex_index``); every other
element is skipped.  Polygons are split into triangle fans.  The numbers of an
ascii file are parsed as float64, whatever type the header declares, and then
walked like binary data.  An element whose lists all have the length of its
first record's (all triangles) is read in one numpy call, others record by
record.  The writer writes binary little endian: double ``x y z``, ``uchar`` /
``int`` face lists.
"""

from __future__ import annotations

import logging
import struct
from collections import namedtuple

import numpy as np

from ..errors import MeshFormatError
from ..files import atomic_write, parses, read_bytes, show
from ..mesh import FaceMesh
from .checks import check_polygon_sizes, fan_triangulate, make_mesh, writable_mesh

__all__ = ["read_ply", "write_ply"]

logger = logging.getLogger(__name__)

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2", "ushort": "u2",
    "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4",
    "double": "f8", "float64": "f8",
}
_FORMATS = {"ascii": "=", "binary_little_endian": "<", "binary_big_endian": ">"}
_FACE_LISTS = ("vertex_indices", "vertex_index")

#: props maps a property name to (value or item dtype, list length dtype or None for a scalar).
_Element = namedtuple("_Element", "name count line props")


def read_ply(path) -> FaceMesh:
    """Read a PLY file (ascii or binary, either byte order) as :func:`tprl.io.read_mesh` does.

    A malformed header, a missing ``vertex`` or ``face`` element or property,
    truncated data, a bad number, an index out of range, a NaN or infinite
    coordinate or no faces is a MeshFormatError.
    """
    data = read_bytes(path)
    fmt, elements, start = _parse_header(path, data)
    vertex = next((e for e in elements if e.name == "vertex"), None)
    face = next((e for e in elements if e.name == "face"), None)
    if vertex is None:
        raise MeshFormatError(path, "the header declares no 'vertex' element")
    missing = [c for c in "xyz" if vertex.props.get(c, (None, True))[1] is not None]
    if missing:
        raise MeshFormatError(path, f"the vertex element has no scalar property {missing[0]!r} (it has: "
                                    f"{_names(vertex.props)})", line=vertex.line)
    if face is None:
        raise MeshFormatError(path, f"the file has no faces (no 'face' element, only {vertex.count} vertices)")
    face_list = next((n for n in _FACE_LISTS if face.props.get(n, (None, None))[1] is not None), None)
    if face_list is None:
        raise MeshFormatError(path, "the face element has no list property 'vertex_indices' (it has: "
                                    f"{_names(face.props)})", line=face.line)
    body, columns = _Body(path, data, start, fmt), {}
    for element in elements:
        names = {"vertex": "xyz", "face": (face_list,)}.get(element.name, ())
        columns.setdefault(element.name, body.element(element, names))
    if body.offset < len(body.buffer):
        logger.debug("%s: data after the last element ignored", path)
    V = np.stack([columns["vertex"][c][0] for c in "xyz"], axis=1).astype(np.float64)
    flat, counts = columns["face"][face_list]
    if flat.dtype.kind == "f":
        if not np.all(np.isfinite(flat) & (flat == np.round(flat))):
            raise MeshFormatError(path, "face indices must be integers")
        if flat.size and np.abs(flat).max() >= 2**62:
            raise MeshFormatError(path, "a face index is too large")
    check_polygon_sizes(path, counts)
    F, polygon = fan_triangulate(counts, flat.astype(np.int64))
    return make_mesh(path, V, F, polygon=polygon)


def _parse_header(path, data: bytes):
    """Return (format name, elements, offset of the data)."""
    if data[:16].split(b"\n", 1)[0].rstrip() != b"ply":
        raise MeshFormatError(path, "not a PLY file: it does not begin with a 'ply' line", line=1)
    pos, lineno, fmt, elements = 0, 0, None, []
    while True:
        newline = data.find(b"\n", pos)
        if newline < 0:
            raise MeshFormatError(path, "the header never ends (no 'end_header' line)")
        raw, pos, lineno = data[pos:newline].rstrip(b"\r"), newline + 1, lineno + 1
        if not raw.isascii():
            raise MeshFormatError(path, "the header holds non-ASCII bytes", line=lineno)
        raw = raw.decode()
        words = raw.split()
        if not words or lineno == 1 or words[0] in ("comment", "obj_info"):
            continue
        key = words[0]
        if key == "end_header":
            break
        if key == "format" and len(words) == 3 and words[1] in _FORMATS:
            fmt = words[1]
        elif key == "format":
            raise MeshFormatError(path, f"unknown format line {show(raw)}; expected 'format ascii|"
                                        "binary_little_endian|binary_big_endian 1.0'", line=lineno)
        elif key == "element" and len(words) == 3 and words[2].isdigit() and len(words[2]) > 18:
            raise MeshFormatError(path, f"element {show(words[1])} announces {show(words[2], 20)} records, more "
                                        "than any file holds", line=lineno)
        elif key == "element" and len(words) == 3 and words[2].isdigit():
            elements.append(_Element(words[1], int(words[2]), lineno, {}))
        elif key == "element":
            raise MeshFormatError(path, f"expected 'element <name> <count>', got {show(raw)}", line=lineno)
        elif key == "property" and not elements:
            raise MeshFormatError(path, "a property comes before any element", line=lineno)
        elif key == "property":
            name, types = words[-1], _property_types(path, words, lineno)
            if name in elements[-1].props:
                raise MeshFormatError(path, f"element {show(elements[-1].name)} declares property {show(name)} twice",
                                      line=lineno)
            elements[-1].props[name] = types
        else:
            raise MeshFormatError(path, f"unknown header keyword {show(key)}", line=lineno)
    if fmt is None:
        raise MeshFormatError(path, "the header has no 'format' line")
    return fmt, elements, pos


def _names(props) -> str:
    """The property names of an element, for messages (a short excerpt if there are many)."""
    return show(", ".join(props), 60) if props else "none"


def _property_types(path, words, lineno):
    """(value dtype, None) of 'property <type> <name>', (item dtype, length dtype) of a list."""
    if len(words) == 3 and words[1] in _TYPES:
        return np.dtype(_TYPES[words[1]]), None
    if len(words) == 5 and words[1] == "list" and words[2] in _TYPES and words[3] in _TYPES:
        if np.dtype(_TYPES[words[2]]).kind == "f":
            raise MeshFormatError(path, f"a list length cannot be of type {words[2]}", line=lineno)
        return np.dtype(_TYPES[words[3]]), np.dtype(_TYPES[words[2]])
    raise MeshFormatError(path, "expected 'property <type> <name>' or 'property list <type> <type> <name>', "
                                f"got {show(' '.join(words))}", line=lineno)


class _Body:
    """The data after the header, read element after element from byte ``offset`` of ``buffer``.

    Binary data is read as it is.  Ascii data is read as the float64 values of
    its tokens, up to the first token that is not a number (an error only if an
    element needs it), and then walked like binary data.
    """

    def __init__(self, path, data: bytes, start: int, fmt: str):
        self.path, self.order, self.offset, self.text = path, _FORMATS[fmt], 0, fmt == "ascii"
        self.bad_token, self.size_note = None, "" if self.text else f" ({len(data)} bytes)"
        self.buffer = memoryview(data)[start:]
        if self.text:
            tokens = data[start:].split()
            try:
                values = np.array(tokens, dtype=np.float64)
            except ValueError:
                k = next(k for k, t in enumerate(tokens) if not parses(float, t))
                values, self.bad_token = np.array(tokens[:k], dtype=np.float64), tokens[k]
            self.buffer = values.tobytes()
        self.raw = np.frombuffer(self.buffer, np.uint8)

    def element(self, element: _Element, names) -> dict:
        """``{name: (values, list lengths)}`` for the properties ``names`` (a scalar has length 1).

        The first record is walked; if every record has its layout (its lists their
        lengths: all triangles), the values are read through strided views, else walked.
        """
        if not element.props:
            return {}
        n, start = element.count, self.offset
        least = sum(self._dtype(d if c is None else c).itemsize for d, c in element.props.values())  # lists empty
        if n * least > len(self.buffer) - start:  # refused before anything is allocated for the records
            raise self._truncated(element, (len(self.buffer) - start) // least)
        found, end = self._walk(element, min(n, 1))
        size = end - start
        if n > 1 and start + n * size > len(self.buffer):
            if all(c is None for _, c in element.props.values()):
                raise self._truncated(element, (len(self.buffer) - start) // size)
        elif n > 1 and all(np.all(self._view(c, at[0] - self._dtype(c).itemsize, n, 1, size) == k[0])
                           for (at, k), (_, c) in zip(found.values(), element.props.values()) if c is not None):
            self.offset = start + n * size
            return {name: (self._view(element.props[name][0], at[0], n, k[0], size).reshape(-1),
                           np.full(n, k[0], dtype=np.int64)) for name, (at, k) in found.items() if name in names}
        if n > 1:
            found, end = self._walk(element, n)
        self.offset = end
        return {name: (self._gather(at, k, element.props[name][0]), k) for name, (at, k) in found.items()
                if name in names}

    def _view(self, dtype, offset: int, n: int, k: int, size: int) -> np.ndarray:
        """(n, k) values of ``dtype`` from byte ``offset``, one row every ``size`` bytes."""
        dtype = self._dtype(dtype)
        return np.ndarray((n, k), dtype, buffer=self.buffer, offset=offset, strides=(size, dtype.itemsize))

    def _walk(self, element, n_records: int):
        """Where the values of each property start, and their number, for the first ``n_records``
        records, found one record at a time; and the offset after them."""
        plan = [(name, self._dtype(d).itemsize, c, c is not None and self._dtype(c).itemsize)
                for name, (d, c) in element.props.items()]
        found = {name: ([], []) for name in element.props}
        offset, size = self.offset, len(self.buffer)
        for record in range(n_records):
            for name, item_size, count_dtype, count_size in plan:
                k = 1
                if count_dtype is not None:
                    k = self._count(offset, count_dtype)
                    if k is None and offset + count_size <= size:
                        raise MeshFormatError(self.path, f"{show(element.name)} {record}: list {show(name)} has "
                                                         "a length that is not a whole number, 0 or more")
                    if k is None:
                        raise self._truncated(element, record)
                    offset += count_size
                found[name][0].append(offset)
                found[name][1].append(k)
                offset += k * item_size
            if offset > size:
                raise self._truncated(element, record)
        return {name: (np.array(s, dtype=np.int64), np.array(k, dtype=np.int64)) for name, (s, k) in found.items()}, offset

    def _dtype(self, dtype: np.dtype) -> np.dtype:
        return np.dtype("=f8") if self.text else dtype.newbyteorder(self.order)

    def _count(self, pos: int, count_dtype: np.dtype):
        """The list length at byte ``pos``; None past the end or if it is not a whole number >= 0."""
        code = "=d" if self.text else self.order + count_dtype.char
        if pos + struct.calcsize(code) > len(self.buffer):
            return None
        (k,) = struct.unpack_from(code, self.buffer, pos)
        return int(k) if k >= 0 and k % 1 == 0 else None

    def _gather(self, starts, lengths, dtype):
        """The values of ``dtype``: ``lengths[r]`` of them from byte ``starts[r]``, for every r."""
        dtype = self._dtype(dtype)
        item = np.arange(lengths.sum(), dtype=np.int64) - np.repeat(np.cumsum(lengths) - lengths, lengths)
        at = np.repeat(starts, lengths) + item * dtype.itemsize
        return np.ascontiguousarray(self.raw[at[:, None] + np.arange(dtype.itemsize)]).view(dtype).reshape(-1)

    def _truncated(self, element, record):
        if self.bad_token is not None:
            return MeshFormatError(self.path, f"element {show(element.name)}: {show(self.bad_token)} is not a number")
        return MeshFormatError(self.path, f"truncated: the file{self.size_note} ends inside record {record} of "
                                          f"element {show(element.name)} ({element.count} announced)")


def write_ply(path, mesh: FaceMesh) -> None:
    """Write ``mesh`` as binary little-endian PLY (``double x y z``, ``list uchar int vertex_indices``), atomically."""
    mesh = writable_mesh(path, mesh)
    if mesh.n_vertices > np.iinfo(np.int32).max:
        raise MeshFormatError(path, f"{mesh.name}: {mesh.n_vertices} vertices do not fit the int indices of PLY")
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
