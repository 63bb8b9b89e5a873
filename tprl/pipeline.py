"""From a scan file to a descriptor in one call: read, find or read the reference points, pre-process, describe.

::

    >>> import tprl
    >>> a = tprl.describe_file("F0001_NE00.obj", landmarks="F0001_NE00.lmk")  # doctest: +SKIP
    >>> b = tprl.describe_file("F0001_HA04.obj", landmarks="auto")            # doctest: +SKIP
    >>> c = tprl.describe_file("F0002_NE00WH_F3D.wrl")                        # doctest: +SKIP
    >>> tprl.compare(a, b, metric="indexed")                                  # doctest: +SKIP

(``c``: a BU-3DFE scan, whose ``.bnd`` beside it gives the reference points.)

:func:`prepare_file` stops before the description (``tprl describe`` uses it
to keep the stages for its figure); :func:`describe_file` goes on to the
:class:`~tprl.descriptor.Descriptor`.  Detected reference points are recorded
in the descriptor's ``meta["landmarks"]`` (:func:`with_detection_record`).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from pathlib import Path

from .data.landmark_files import landmark_file_beside, read_scan_landmarks
from .descriptor import Descriptor, DescriptorConfig, check_reference_points_apart, describe
from .errors import ConfigError, ConfigTypeError, MissingLandmarkError
from .mesh import REFERENCE_LANDMARKS, check_landmarks_on_surface, check_surface, mean_edge_length
from .preprocess import PreprocessConfig, preprocess

__all__ = ["describe_file", "prepare_file", "with_detection_record"]

log = logging.getLogger("tprl.pipeline")


def prepare_file(path, landmarks=None, *, raw: bool = False, preprocess_config: PreprocessConfig | None = None,
                 **preprocess_options):
    """Read a scan, give it its reference points and pre-process it.

    Parameters
    ----------
    path : str or path-like
        A mesh file (``.obj .ply .off .stl .wrl``) or a range image (Bosphorus
        ``.bnt``, FRGC ``.abs``, ``.abs.gz``), in millimetres (:func:`tprl.io.read_mesh`).
    landmarks : path, "auto", mapping or None
        A landmark file: BU-3DFE ``.bnd``, Bosphorus ``.lm3`` (the reference
        points as the database's reader finds them) or tprl's text format
        (``tprl.io.read_landmarks``: right eye outer corner, left eye outer
        corner, nose tip), see :func:`tprl.data.landmark_files.read_scan_landmarks`;
        ``"auto"`` to detect the points from the geometry
        (:func:`tprl.landmarks.with_detected_landmarks`); a mapping of landmark
        name to point; or None (the default) for the database's landmark file
        beside the scan (:func:`tprl.data.landmark_files.landmark_file_beside`:
        the ``.bnd`` beside a ``.wrl``, the ``.lm3`` beside a ``.bnt``; logged).
        A file or mapping must hold the three, on the surface (within
        ``landmark_tolerance`` of the pre-processing, by default
        :func:`tprl.mesh.landmark_tolerance`) and apart
        (:func:`tprl.descriptor.check_reference_points_apart`).
    raw : bool
        Pre-process as a raw scan (:meth:`PreprocessConfig.for_raw_scans`).
    preprocess_config : PreprocessConfig, optional
        The pre-processing; by default :class:`PreprocessConfig`'s defaults (or
        the raw-scan preset with ``raw``).  None of it runs with
        ``preprocess_config=False``: the mesh is described as it is.
    **preprocess_options
        Fields of :class:`PreprocessConfig` laid over it, e.g. ``target_vertices=8000``.

    Returns
    -------
    mesh : FaceMesh
        The pre-processed face with its reference points.
    detected : DetectedLandmarks or None
        What the detector found, with ``landmarks="auto"``.

    Raises
    ------
    TprlError
        An unreadable file, a mesh no step can use (:func:`tprl.mesh.check_surface`),
        a bad landmark file, no landmarks given and none beside the scan (a
        MissingLandmarkError), no face found, a pre-processing step that fails; each
        message names the file (the landmark file for an error in it).
    ConfigError
        ``raw`` with a ``preprocess_config`` (or ``False``), or an unknown pre-processing option.
    """
    from .io import read_mesh

    skip = preprocess_config is False
    if skip and (raw or preprocess_options):
        raise ConfigError("raw and pre-processing options need the pre-processing (preprocess_config=False skips it)")
    if not skip and preprocess_config is not None and not isinstance(preprocess_config, PreprocessConfig):
        raise TypeError(f"preprocess_config must be a PreprocessConfig, False or None, "
                        f"got {type(preprocess_config).__name__}")
    if raw and preprocess_config is not None and not skip:
        raise ConfigError("give raw=True or a preprocess_config, not both (PreprocessConfig.for_raw_scans() "
                          "is the raw-scan config)")
    mesh = read_mesh(path)
    check_surface(mesh.V, mesh.F, name=mesh.name)
    if landmarks is None:
        found = landmark_file_beside(path, required=True)
        log.info("%s: landmarks from %s (%s)", path, found.path, found.what)
        landmarks = found.path
    tolerance = None if skip else preprocess_options.get(
        "landmark_tolerance", preprocess_config.landmark_tolerance if preprocess_config else None)
    detected = None
    if isinstance(landmarks, str) and landmarks == "auto":
        from .landmarks import with_detected_landmarks

        mesh, detected = with_detected_landmarks(mesh)  # on a copy cleaned as a raw scan
    elif isinstance(landmarks, Mapping):
        source = f"the landmarks given for {mesh.name}"
        given = [str(n) for n in landmarks]
        missing = [n for n in REFERENCE_LANDMARKS if n not in given]
        if missing:
            raise MissingLandmarkError(f"{source}: no landmark {missing[0]!r} (given: {', '.join(given) or 'none'})")
        mesh = mesh.with_landmarks(dict(landmarks))  # each a finite (3,) point
        check_landmarks_on_surface(mesh.V, mesh.F, [mesh.landmarks[n] for n in given], given, source=source,
                                   tolerance=tolerance)
        _check_apart(mesh, source)
    else:
        mesh = mesh.with_landmarks(read_scan_landmarks(Path(landmarks), mesh, names=REFERENCE_LANDMARKS,
                                                       tolerance=tolerance))
        _check_apart(mesh, str(landmarks))
    if not skip:
        base = preprocess_config or (PreprocessConfig.for_raw_scans() if raw else PreprocessConfig())
        mesh = preprocess(mesh, base, **preprocess_options).mesh
    return mesh, detected


def _check_apart(mesh, source: str) -> None:
    """The reference points as given, before the pre-processing moves them to vertices, must not coincide."""
    check_reference_points_apart({n: mesh.landmarks[n] for n in REFERENCE_LANDMARKS}, mean_edge_length(mesh.V, mesh.F),
                                 source=source)


def with_detection_record(descriptor: Descriptor, detected) -> Descriptor:
    """``descriptor`` with the detected reference points recorded in ``meta["landmarks"]`` (unchanged for None)."""
    if detected is None:
        return descriptor
    return dataclasses.replace(descriptor, meta={**descriptor.meta, "landmarks": detected.record()})


def describe_file(path, landmarks=None, *, raw: bool = False, preprocess_config: PreprocessConfig | None = None,
                  descriptor_config: DescriptorConfig | None = None, **options) -> Descriptor:
    """Read, pre-process and describe a scan file: the shortest path from a file to a Descriptor.

    Parameters
    ----------
    path, landmarks, raw, preprocess_config
        As in :func:`prepare_file`.
    descriptor_config : DescriptorConfig, optional
        How the face is described (the defaults if omitted).
    **options
        Fields of :class:`~tprl.descriptor.DescriptorConfig` (``levels``,
        ``lines``, ``geodesic``, ...) or of :class:`PreprocessConfig`
        (``target_vertices``, ...), each routed to its own config.

    Returns
    -------
    Descriptor
        With ``meta["landmarks"]`` recording the detection when ``landmarks="auto"``.

    Raises
    ------
    TprlError, ValueError, TypeError
        As :func:`prepare_file` and :func:`tprl.describe`; an option that is
        a field of neither config is a TypeError naming it.

    Examples
    --------
    >>> import tempfile, tprl
    >>> from tprl.data.synthetic import synthetic_face
    >>> face = synthetic_face(resolution=3.0).mesh
    >>> folder = tempfile.mkdtemp()
    >>> tprl.write_mesh(f"{folder}/face.obj", face)
    >>> tprl.write_landmarks(f"{folder}/face.txt", face.landmarks)
    >>> d = tprl.describe_file(f"{folder}/face.obj", f"{folder}/face.txt", target_vertices=3000, levels=8, lines=12)
    >>> d.points.shape
    (8, 12, 3)
    """
    pre_fields = {f.name for f in dataclasses.fields(PreprocessConfig)}
    desc_fields = {f.name for f in dataclasses.fields(DescriptorConfig)}
    unknown = sorted(set(options) - pre_fields - desc_fields)
    if unknown:
        raise ConfigTypeError(f"unknown option {unknown[0]!r}: not a field of PreprocessConfig nor of DescriptorConfig")
    mesh, detected = prepare_file(path, landmarks, raw=raw, preprocess_config=preprocess_config,
                                  **{k: v for k, v in options.items() if k in pre_fields})
    descriptor = describe(mesh, descriptor_config, **{k: v for k, v in options.items() if k in desc_fields})
    return with_detection_record(descriptor, detected)
