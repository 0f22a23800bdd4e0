"""Grid files: HDF5 data plus an XDMF (v3) description that ParaView opens directly.

Layout of the HDF5 file: one group per block, ``/block_<b>/XYZ`` (ni, nj, nk, 3) node
coordinates and ``/block_<b>/<name>`` (ni, nj, nk) or (ni, nj, nk, 3) node fields. The
XDMF file holds a spatial collection of ``3DSMesh`` grids whose Topology dimensions are
"ni nj nk" (C order, the last index fastest, as the arrays are stored) and an ``XYZ``
geometry, with each field as a node-centred Scalar or Vector attribute.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence

import h5py
import numpy as np


def write_grid(path: str | os.PathLike, blocks: Sequence[np.ndarray],
               fields: Sequence[Mapping[str, np.ndarray]] | None = None) -> str:
    """Write block node lattices (and node fields) to ``path``.h5 and ``path``.xmf.

    Parameters
    ----------
    path : file stem (extension ignored), e.g. "out/pipe".
    blocks : per block, (ni, nj, nk, 3) node coordinates, m.
    fields : per block, {name: (ni, nj, nk) or (ni, nj, nk, 3) array}.

    Returns
    -------
    The path of the .xmf file.
    """
    stem = os.path.splitext(os.fspath(path))[0]
    h5name = stem + ".h5"
    fields = fields or [{} for _ in blocks]
    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    coll = ET.SubElement(domain, "Grid", Name="blocks", GridType="Collection",
                         CollectionType="Spatial")
    href = os.path.basename(h5name)
    with h5py.File(h5name, "w") as h5:
        for b, (nodes, flds) in enumerate(zip(blocks, fields, strict=True)):
            nodes = np.ascontiguousarray(nodes, dtype=np.float64)
            ni, nj, nk, _ = nodes.shape
            g = h5.create_group(f"block_{b}")
            g.create_dataset("XYZ", data=nodes)
            grid = ET.SubElement(coll, "Grid", Name=f"block_{b}", GridType="Uniform")
            ET.SubElement(grid, "Topology", TopologyType="3DSMesh",
                          Dimensions=f"{ni} {nj} {nk}")
            geo = ET.SubElement(grid, "Geometry", GeometryType="XYZ")
            item = ET.SubElement(geo, "DataItem", Dimensions=f"{ni} {nj} {nk} 3",
                                 NumberType="Float", Precision="8", Format="HDF")
            item.text = f"{href}:/block_{b}/XYZ"
            for name, arr in flds.items():
                arr = np.ascontiguousarray(arr, dtype=np.float64)
                if arr.shape[:3] != (ni, nj, nk) or arr.ndim not in (3, 4):
                    raise ValueError(f"field {name!r} shape {arr.shape} is not a node field "
                                     f"of ({ni}, {nj}, {nk})")
                g.create_dataset(name, data=arr)
                kind = "Scalar" if arr.ndim == 3 else "Vector"
                att = ET.SubElement(grid, "Attribute", Name=name, AttributeType=kind,
                                    Center="Node")
                dims = " ".join(str(d) for d in arr.shape)
                it = ET.SubElement(att, "DataItem", Dimensions=dims, NumberType="Float",
                                   Precision="8", Format="HDF")
                it.text = f"{href}:/block_{b}/{name}"
    xmf = stem + ".xmf"
    ET.indent(root)
    with open(xmf, "w") as fh:
        fh.write('<?xml version="1.0" ?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n')
        fh.write(ET.tostring(root, encoding="unicode"))
        fh.write("\n")
    return xmf
