"""Finite-element model of a clamped T-shaped workpiece, reduced to modes at the cut point.

The seed paper (section 3.3, eqs. 2-4 and 6) models the workpiece as a linear elastic body,
rho u_tt = div(sigma) + s, with Rayleigh damping added on the discrete level and the part of the
boundary clamped to the machine table held fixed (u = 0 on Gamma_T). Here the body is the T-shaped
part of its section 2.4: a vertical bar (height H, width W, depth D) standing on a flange (the
"T" mounted upside down on the dynamometer), meshed with 27-node triquadratic hexahedra
(scikit-fem ``ElementHex2``). Quadratic elements bend without shear locking, so one element
through the thickness of a thin bar is enough.

The generalized eigenproblem K phi = w^2 M phi is solved for the lowest modes by block
shift-invert Lanczos with spectrum slicing (:func:`lowest_modes`); with mass-normalised phi_j
and Rayleigh damping C = alpha M + beta K (classical damping, so the modes decouple exactly) the
receptance between the force resultant and the mean
displacement of the cut region P is

    G(w) = sum_j phi_j(P) phi_j(P)^T / (w_j^2 - w^2 + 2 i zeta_j w_j w),
    zeta_j = alpha / (2 w_j) + beta w_j / 2,

which is the wire form of a mode with k_j = w_j^2 / |phi_j(P)|^2 and direction
phi_j(P) / |phi_j(P)|. The cutting force is spread uniformly over the top-facing boundary within
``cut_radius`` of the cut point (the surface the cutter engages); a point load on a continuum has
an unbounded local compliance, a load spread over the contact does not.

Frames: the workpiece frame has its origin at the centre of the top face of the bar, z up (the
tool axis), x along the bar depth D, y across the bar width W. ``rotation`` [rad] turns the
workpiece about z into the tool frame (x feed, y normal to the feed, z tool axis): 0 means the
feed runs along the bar (a slot along its top edge), pi/2 across it.

References
----------
Seed paper, sections 2.4 (T-shaped workpieces) and 3.3 (eqs. 2-7).
Grimes, R.G., Lewis, J.G., Simon, H.D. (1994). A shifted block Lanczos algorithm for solving
sparse symmetric generalized eigenproblems. SIAM J. Matrix Anal. Appl. 15:228-272.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import InvalidInputError
from ..model import ModalSet

#: default element edge length [m]: one quadratic element per 10 mm reproduces the bending
#: frequencies of the seed paper's bars within 1 % of a mesh twice as fine
DEFAULT_ELEMENT_SIZE = 0.010
#: most elements in a mesh: 1000 quadratic hexahedra are ~30 000 dofs, a solve of some ten
#: seconds and ~1 GB (the default 10 mm mesh of the 140 mm T-bar has 240)
MAX_ELEMENTS = 1000
#: modes whose motion at the cut point is below this fraction of the largest are dropped: they
#: contribute nothing to the receptance there and would carry a near-infinite modal stiffness
MIN_PARTICIPATION = 1e-8


# ------------------------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class TBar:
    """Geometry of a T-shaped workpiece: a vertical bar on a clamped flange.

    Parameters
    ----------
    bar_height : float
        Height H of the vertical bar above the flange [m].
    bar_width : float
        Width W of the bar (its thin dimension, along y of the workpiece frame) [m].
    bar_depth : float
        Depth D of the bar and of the flange (along x of the workpiece frame) [m].
    base_width : float
        Width of the flange along y [m]; at least ``bar_width``.
    base_thickness : float
        Thickness of the flange [m]; its bottom face is clamped. 0 clamps the root of the bar
        (a cantilever plate).
    element_size : float or None
        Target element edge length [m]; None: :data:`DEFAULT_ELEMENT_SIZE`.
    """

    bar_height: float
    bar_width: float
    bar_depth: float = 0.100
    base_width: float = 0.050
    base_thickness: float = 0.020
    element_size: float | None = None


@dataclass(frozen=True)
class Material:
    """Isotropic linear thermo-elastic material with Rayleigh damping.

    Parameters
    ----------
    youngs_modulus : float
        Young's modulus E [Pa].
    poisson_ratio : float
        Poisson's ratio nu [-].
    density : float
        Mass density rho [kg/m^3].
    rayleigh_alpha : float
        Mass-proportional damping alpha of C = alpha M + beta K [1/s].
    rayleigh_beta : float
        Stiffness-proportional damping beta [s].
    conductivity : float
        Heat conductivity kappa [W/(m K)].
    specific_heat : float
        Specific heat c_v [J/(kg K)].
    """

    youngs_modulus: float
    poisson_ratio: float
    density: float
    rayleigh_alpha: float = 0.0
    rayleigh_beta: float = 0.0
    conductivity: float = 130.0
    specific_heat: float = 960.0


@dataclass(frozen=True)
class Block:
    """Geometry of a rectangular block clamped at its bottom face.

    Workpiece frame: origin at the centre of the top face, z up; the block fills
    x in [-L/2, L/2], y in [-W/2, W/2], z in [-H, 0].

    Parameters
    ----------
    length : float
        Length L along x [m].
    width : float
        Width W along y [m].
    height : float
        Height H along z [m]; the face z = -H is clamped.
    element_size : float or None
        Target element edge length [m]; None: :data:`DEFAULT_ELEMENT_SIZE`.
    """

    length: float
    width: float
    height: float
    element_size: float | None = None


@dataclass(frozen=True)
class ImportedMesh:
    """A volume mesh read from a file with ``meshio``, clamped at named faces or at a plane.

    Parameters
    ----------
    path : str
        The mesh file (any volume format ``meshio`` reads: tetrahedra or hexahedra).
    digest : str
        SHA-256 of the file's content: the cache key, so that an edited file is read anew.
    clamped_sets : tuple of str
        Names of facet sets (``meshio`` cell sets, gmsh physical groups) held fixed.
    clamped_plane : tuple (int, float) or None
        (axis 0/1/2, coordinate [m]): the boundary facets lying in that plane are held fixed.
    scale : float
        Length of one file unit [m] (1e-3: coordinates in mm).
    """

    path: str
    digest: str
    clamped_sets: tuple[str, ...] = ()
    clamped_plane: tuple[int, float] | None = None
    scale: float = 1e-3


#: most free degrees of freedom of a block or an imported mesh (about 2000 quadratic hexahedra
#: or 14 000 quadratic tetrahedra; a solve of some ten seconds for the lowest modes)
MAX_DOFS = 60_000


def file_digest(path: str) -> str:
    """SHA-256 of a file's content (hex) [-]; an unreadable file is an input error."""
    import hashlib

    try:
        with open(path, "rb") as fh:
            return hashlib.sha256(fh.read()).hexdigest()
    except OSError as exc:
        raise InvalidInputError("workpiece.geometry.path", path, f"a readable mesh file ({exc.strerror})") from exc


# ------------------------------------------------------------------------------------ results
@dataclass(frozen=True)
class WorkpieceModes:
    """Modes of a finite-element workpiece at its cut point.

    Parameters
    ----------
    modes : ModalSet
        The modes in the tool frame, in the form every solver takes.
    freq : ndarray, shape (n,)
        Natural frequencies [Hz].
    shape : ndarray, shape (n, 3)
        Mean displacement of the mass-normalised modes over the cut region, workpiece frame
        [m/sqrt(kg)].
    cut_point : ndarray, shape (3,)
        Centroid of the cut region actually loaded, workpiece frame [m].
    dofs : int
        Free degrees of freedom of the mesh [-].
    elements : int
        Elements of the mesh [-].
    elapsed : float
        Wall time of the finite-element solve (0 when served from the cache) [s].
    """

    modes: ModalSet
    freq: np.ndarray
    shape: np.ndarray
    cut_point: np.ndarray
    dofs: int
    elements: int
    elapsed: float


@dataclass(frozen=True, eq=False)
class ElasticModel:
    """Assembled finite-element matrices of a clamped workpiece (free degrees of freedom only).

    Parameters
    ----------
    geometry : TBar
    material : Material
    mesh : skfem.MeshHex
        The hexahedral mesh [m].
    scalar_basis : skfem.Basis
        Scalar ``ElementHex2`` basis on the mesh; vector dof ``3 k + c`` is component c of
        scalar dof k.
    free : ndarray of int
        Vector dofs not held by the clamp.
    K, M : scipy.sparse.csc_matrix
        Stiffness [N/m] and mass [kg] restricted to the free dofs.
    """

    geometry: TBar
    material: Material
    mesh: object
    scalar_basis: object
    free: np.ndarray
    K: sp.csc_matrix
    M: sp.csc_matrix

    @property
    def damping(self) -> sp.csc_matrix:
        """Rayleigh damping alpha M + beta K [N s/m]."""
        return (self.material.rayleigh_alpha * self.M + self.material.rayleigh_beta * self.K).tocsc()


# -------------------------------------------------------------------------------- validation
def _check(name: str, value, ok: bool, expected: str) -> None:
    if not ok:
        raise InvalidInputError(name, value, expected)


def _finite_positive(name: str, value: float) -> None:
    _check(name, value, isinstance(value, (int, float)) and math.isfinite(value) and value > 0, "> 0")


def validate_geometry(g: TBar) -> None:
    """Raise :class:`InvalidInputError` unless ``g`` describes a meshable T-bar."""
    for name in ("bar_height", "bar_width", "bar_depth"):
        _finite_positive(f"workpiece.geometry.{name}", getattr(g, name))
    _check("workpiece.geometry.base_thickness", g.base_thickness,
           math.isfinite(g.base_thickness) and g.base_thickness >= 0, ">= 0 m")
    if g.base_thickness > 0:
        _check("workpiece.geometry.base_width", g.base_width,
               math.isfinite(g.base_width) and g.base_width >= g.bar_width, f">= bar_width ({g.bar_width} m)")
    if g.element_size is not None:
        _finite_positive("workpiece.geometry.element_size", g.element_size)


def validate_material(m: Material) -> None:
    """Raise :class:`InvalidInputError` unless ``m`` is a physical isotropic material."""
    for name in ("youngs_modulus", "density", "conductivity", "specific_heat"):
        _finite_positive(f"workpiece.material.{name}", getattr(m, name))
    _check("workpiece.material.poisson_ratio", m.poisson_ratio,
           math.isfinite(m.poisson_ratio) and -1 < m.poisson_ratio < 0.5, "in (-1, 0.5)")
    for name in ("rayleigh_alpha", "rayleigh_beta"):
        v = getattr(m, name)
        _check(f"workpiece.material.{name}", v, math.isfinite(v) and v >= 0, ">= 0")


# -------------------------------------------------------------------------------------- mesh
def _axis(breaks: list[float], h: float) -> np.ndarray:
    breaks = sorted(set(breaks))
    counts = [max(1, math.ceil(min((b - a) / h, 1e7) - 1e-9)) for a, b in zip(breaks[:-1], breaks[1:])]
    _check("workpiece.geometry.element_size", h, sum(counts) <= MAX_ELEMENTS,
           f"a mesh of at most {MAX_ELEMENTS} elements (a larger element size)")
    parts = [np.linspace(a, b, n + 1) for a, b, n in zip(breaks[:-1], breaks[1:], counts)]
    return np.unique(np.concatenate(parts))


def t_bar_mesh(g: TBar):
    """Structured hexahedral mesh of the T-bar in the workpiece frame.

    Parameters
    ----------
    g : TBar
        Geometry [m].

    Returns
    -------
    skfem.MeshHex
        Mesh with the bar in z in [-H, 0], the flange in [-H - t_base, -H] [m].
    """
    from skfem import MeshHex

    validate_geometry(g)
    h = DEFAULT_ELEMENT_SIZE if g.element_size is None else g.element_size
    H, W, D = g.bar_height, g.bar_width, g.bar_depth
    tb = g.base_thickness
    Bw = max(g.base_width, W) if tb > 0 else W
    x = _axis([-D / 2, D / 2], h)
    y = _axis([-Bw / 2, -W / 2, W / 2, Bw / 2], h)
    z = _axis([-H - tb, -H, 0.0], h)
    n_cells = (x.size - 1) * (y.size - 1) * (z.size - 1)
    _check("workpiece.geometry.element_size", h, n_cells <= 4 * MAX_ELEMENTS,
           f"a mesh of at most {MAX_ELEMENTS} elements (a larger element size)")
    mesh = MeshHex.init_tensor(x, y, z)
    c = mesh.p[:, mesh.t].mean(axis=1)
    outside = (c[2] > -H) & (np.abs(c[1]) > W / 2)
    if outside.any():
        mesh = mesh.remove_elements(np.nonzero(outside)[0])
    _check("workpiece.geometry.element_size", h, mesh.nelements <= MAX_ELEMENTS,
           f"a mesh of at most {MAX_ELEMENTS} elements (a larger element size)")
    return mesh


def validate_block(g: Block) -> None:
    """Raise :class:`InvalidInputError` unless ``g`` describes a meshable block."""
    for name in ("length", "width", "height"):
        _finite_positive(f"workpiece.geometry.{name}", getattr(g, name))
    if g.element_size is not None:
        _finite_positive("workpiece.geometry.element_size", g.element_size)


def _node_count(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> int:
    """Nodes of a full tensor grid of quadratic hexahedra on the vertex planes x, y, z [-]."""
    return (2 * x.size - 1) * (2 * y.size - 1) * (2 * z.size - 1)


def block_mesh(g: Block):
    """Structured hexahedral mesh of a block (top face at z = 0, clamped face at z = -H).

    Unlike the T-bar, a block is limited by its degrees of freedom (:data:`MAX_DOFS`), not by
    :data:`MAX_ELEMENTS`: a 5 mm mesh of a 90 x 60 x 30 mm block has 1296 elements.

    Parameters
    ----------
    g : Block
        Geometry [m].

    Returns
    -------
    skfem.MeshHex
    """
    from skfem import MeshHex

    validate_block(g)
    h = DEFAULT_ELEMENT_SIZE if g.element_size is None else g.element_size
    planes = []
    for a, b in ((-g.length / 2, g.length / 2), (-g.width / 2, g.width / 2), (-g.height, 0.0)):
        n = max(1, math.ceil(min((b - a) / h, 1e7) - 1e-9))
        _check("workpiece.geometry.element_size", h, n <= MAX_DOFS, f"at most {MAX_DOFS} degrees of freedom")
        planes.append(np.linspace(a, b, n + 1))
    _check("workpiece.geometry.element_size", h, 3 * _node_count(*planes) <= MAX_DOFS,
           f"a mesh of at most {MAX_DOFS} degrees of freedom (a larger element size)")
    return MeshHex.init_tensor(*planes)


#: meshio cell types read as volume elements, and the quadratic element used on them
_VOLUME_CELLS = ("tetra", "hexahedron")


def read_mesh(g: ImportedMesh):
    """Read an imported volume mesh with ``meshio`` and convert it for scikit-fem.

    Parameters
    ----------
    g : ImportedMesh
        The file and its clamp.

    Returns
    -------
    mesh : skfem.MeshTet or skfem.MeshHex
        The linear mesh in metres; its named facet sets are in ``mesh.boundaries``.
    element : skfem.Element
        Quadratic element on it (``ElementTetP2`` or ``ElementHex2``).
    """
    import meshio
    from skfem import ElementHex2, ElementTetP2, MeshHex, MeshTet
    from skfem.io.meshio import from_meshio

    field = "workpiece.geometry.path"
    try:
        m = meshio.read(g.path)
    except Exception as exc:  # meshio raises many types for a file it cannot parse
        raise InvalidInputError(field, g.path, f"a volume mesh meshio can read ({type(exc).__name__}: {exc})") from exc
    kinds = [c.type for c in m.cells if c.type in _VOLUME_CELLS]
    _check(field, g.path, len(set(kinds)) == 1,
           f"a mesh of one volume cell type out of {list(_VOLUME_CELLS)} (found {sorted({c.type for c in m.cells})})")
    _check("workpiece.geometry.file_unit_mm", g.scale * 1e3, math.isfinite(g.scale) and g.scale > 0, "> 0 mm")
    mesh = from_meshio(m)
    mesh = mesh.scaled(g.scale) if g.scale != 1.0 else mesh
    element = ElementTetP2() if isinstance(mesh, MeshTet) else ElementHex2()
    _check(field, g.path, isinstance(mesh, (MeshTet, MeshHex)), "a tetrahedral or hexahedral mesh")
    # nodes of the quadratic mesh: vertices + edges (+ faces + cells for hexahedra)
    nodes = mesh.nvertices + mesh.edges.shape[1]
    if isinstance(mesh, MeshHex):
        nodes += mesh.facets.shape[1] + mesh.nelements
    _check(field, g.path, 3 * nodes <= MAX_DOFS,
           f"a mesh of at most {MAX_DOFS} degrees of freedom with quadratic elements (got {3 * nodes})")
    return mesh, element


def clamped_facets(g: ImportedMesh, mesh) -> np.ndarray:
    """Boundary facets of an imported mesh held fixed: its named sets and the clamp plane.

    Raises :class:`InvalidInputError` naming the field when a set is missing or the clamp
    selects no facet.
    """
    boundary = mesh.boundary_facets()
    chosen = []
    named = dict(mesh.boundaries or {})
    for i, name in enumerate(g.clamped_sets):
        _check(f"workpiece.geometry.clamped_sets[{i}]", name, name in named,
               f"a facet set of the mesh (it has {sorted(named) or 'none'})")
        f = np.asarray(named[name]).ravel()
        _check(f"workpiece.geometry.clamped_sets[{i}]", name, f.size > 0, "a set of at least one facet")
        chosen.append(f)
    if g.clamped_plane is not None:
        axis, value = g.clamped_plane
        fp = mesh.p[axis][mesh.facets[:, boundary]]
        tol = 1e-6 * float(np.ptp(mesh.p, axis=1).max())
        on = np.all(np.abs(fp - value) <= tol, axis=0)
        _check("workpiece.geometry.clamped_plane", {"axis": "xyz"[axis], "coordinate_mm": value * 1e3}, bool(on.any()),
               "a plane containing boundary facets of the mesh")
        chosen.append(boundary[on])
    facets = np.unique(np.concatenate(chosen)) if chosen else np.zeros(0, dtype=np.int64)
    _check("workpiece.geometry.clamped_sets", list(g.clamped_sets), facets.size > 0,
           "a clamped face: a named facet set of the mesh or clamped_plane")
    return facets


@functools.lru_cache(maxsize=16)
def mesh_and_basis(geometry):
    """The mesh of ``geometry`` and its scalar quadratic basis (cached by geometry).

    Parameters
    ----------
    geometry : TBar, Block or ImportedMesh

    Returns
    -------
    mesh : skfem.Mesh
    basis : skfem.Basis
        ``ElementHex2`` (T-bar, block, hexahedral import) or ``ElementTetP2`` basis.
    """
    from skfem import Basis, ElementHex2

    if isinstance(geometry, ImportedMesh):
        mesh, element = read_mesh(geometry)
        return mesh, Basis(mesh, element)
    mesh = block_mesh(geometry) if isinstance(geometry, Block) else t_bar_mesh(geometry)
    return mesh, Basis(mesh, ElementHex2())


# --------------------------------------------------------------------------------- assembly
def _local_matrices(corners: np.ndarray, forms: tuple, vector: bool) -> list[np.ndarray]:
    """Element matrices of ``forms`` on one hexahedron with vertices ``corners`` (3, 8)."""
    from skfem import Basis, ElementHex2, ElementVector, MeshHex, asm

    one = MeshHex(corners, np.arange(8, dtype=np.int64)[:, None])
    basis = Basis(one, ElementVector(ElementHex2()) if vector else ElementHex2())
    order = basis.element_dofs[:, 0]
    return [asm(f, basis).toarray()[np.ix_(order, order)] for f in forms]


#: element matrices by (caller's key of the forms, element shape); bounded, oldest dropped first
_LOCAL_CACHE: dict = {}
_LOCAL_CACHE_SIZE = 256


def _assemble_direct(sb, forms: tuple, vector: bool) -> list[sp.csr_matrix]:
    """Global matrices integrated element by element by scikit-fem (any mesh), with vector dof
    ``3 k + c`` = component c of scalar dof k."""
    from skfem import Basis, ElementVector, asm

    if not vector:
        return [asm(f, sb).tocsr() for f in forms]
    vb = Basis(sb.mesh, ElementVector(sb.elem), quadrature=sb.quadrature)
    # map scikit-fem's numbering of the vector basis onto 3 k + c explicitly
    perm = np.empty(vb.N, dtype=np.int64)
    sd = sb.element_dofs  # (nloc, nel)
    vd = vb.element_dofs.reshape(sd.shape[0], 3, -1)  # ElementVector: dof 3 i + c of the element
    perm[vd.ravel()] = (3 * sd[:, None, :] + np.arange(3)[None, :, None]).ravel()
    P = sp.csr_matrix((np.ones(vb.N), (perm, np.arange(vb.N))), shape=(vb.N, vb.N))
    return [(P @ asm(f, vb) @ P.T).tocsr() for f in forms]


def assemble(mesh, sb, forms: tuple, vector: bool, key: tuple | None = None) -> list[sp.csr_matrix]:
    """Global matrices of scikit-fem bilinear ``forms`` with ``ElementHex2`` (vector or scalar).

    A structured mesh has only a handful of distinct element shapes, so each is integrated once
    by scikit-fem on a single-element mesh and scattered to all its copies; integrating every
    element anew would cost minutes for the same matrices.

    Parameters
    ----------
    mesh : skfem.MeshHex
        The mesh [m].
    sb : skfem.Basis
        Scalar ``ElementHex2`` basis on the mesh (its element dofs number the nodes).
    forms : tuple of skfem.BilinearForm
        The forms.
    vector : bool
        True: three displacement components per node (vector dof ``3 k + c``).
    key : tuple, optional
        Hashable identity of ``forms`` (their coefficients); given, element matrices are reused
        across meshes with elements of the same shape.

    Returns
    -------
    list of scipy.sparse.csr_matrix
    """
    from skfem import MeshHex

    if not isinstance(mesh, MeshHex):
        return _assemble_direct(sb, forms, vector)
    corners = mesh.p[:, mesh.t]  # (3, 8, nel)
    rel = corners - corners[:, :1, :]
    scale = float(np.abs(rel).max())
    shape_codes = np.round(rel / scale * 1e9).astype(np.int64).reshape(24, -1).T
    shapes, which = np.unique(shape_codes, axis=0, return_inverse=True)
    which = np.asarray(which).ravel()
    if shapes.shape[0] > _LOCAL_CACHE_SIZE:  # an unstructured mesh: no shape repeats enough
        return _assemble_direct(sb, forms, vector)
    local = []
    for s in range(shapes.shape[0]):
        corners_s = rel[:, :, int(np.argmax(which == s))]
        ck = None if key is None else (key, vector, corners_s.round(12).tobytes())
        if ck is not None and ck in _LOCAL_CACHE:
            local.append(_LOCAL_CACHE[ck])
            continue
        mats = _local_matrices(corners_s, forms, vector)
        if ck is not None:
            if len(_LOCAL_CACHE) >= _LOCAL_CACHE_SIZE:
                _LOCAL_CACHE.pop(next(iter(_LOCAL_CACHE)))
            _LOCAL_CACHE[ck] = mats
        local.append(mats)
    sd = sb.element_dofs  # (27, nel)
    if vector:
        dofs = (3 * sd[:, None, :] + np.arange(3)[None, :, None]).reshape(81, -1)
        n = 3 * sb.N
    else:
        dofs, n = sd, sb.N
    nloc = dofs.shape[0]
    rows = np.broadcast_to(dofs[:, None, :], (nloc, nloc, dofs.shape[1])).ravel()
    cols = np.broadcast_to(dofs[None, :, :], (nloc, nloc, dofs.shape[1])).ravel()
    out = []
    for i in range(len(forms)):
        Ae = np.stack([loc[i] for loc in local])[which]  # (nel, nloc, nloc)
        out.append(sp.coo_matrix((Ae.transpose(1, 2, 0).ravel(), (rows, cols)), shape=(n, n)).tocsr())
    return out


def clamped_nodes(geometry, sb) -> np.ndarray:
    """Scalar dofs on the clamped face Gamma_T (bottom of the flange or block, root of the bar,
    or the named faces of an imported mesh)."""
    if isinstance(geometry, ImportedMesh):
        return np.unique(sb.get_dofs(facets=clamped_facets(geometry, sb.mesh)).flatten())
    if isinstance(geometry, Block):
        z_clamp, size = -geometry.height, max(geometry.height, geometry.length, geometry.width)
    else:
        z_clamp = -geometry.bar_height - geometry.base_thickness
        size = max(geometry.bar_height, geometry.bar_depth)
    return np.nonzero(np.abs(sb.doflocs[2] - z_clamp) < 1e-9 * size)[0]


@functools.lru_cache(maxsize=16)
def elastic_model(geometry: TBar, material: Material) -> ElasticModel:
    """Assemble the clamped finite-element model (cached by geometry and material).

    Parameters
    ----------
    geometry : TBar
        Geometry [m].
    material : Material
        Material [SI].

    Returns
    -------
    ElasticModel
    """
    from skfem import BilinearForm
    from skfem.helpers import dot
    from skfem.models.elasticity import linear_elasticity

    validate_material(material)
    mesh, sb = mesh_and_basis(geometry)
    E, nu = material.youngs_modulus, material.poisson_ratio
    lam = E * nu / ((1 + nu) * (1 - 2 * nu))
    mu = E / (2 * (1 + nu))
    rho = material.density

    @BilinearForm
    def mass(u, v, w):
        return rho * dot(u, v)

    K, M = assemble(mesh, sb, (linear_elasticity(lam, mu), mass), vector=True, key=("elastic", lam, mu, rho))
    clamped = clamped_nodes(geometry, sb)
    fixed = (3 * clamped[:, None] + np.arange(3)[None, :]).ravel()
    free = np.setdiff1d(np.arange(K.shape[0]), fixed)
    return ElasticModel(
        geometry=geometry, material=material, mesh=mesh, scalar_basis=sb, free=free,
        K=K[free][:, free].tocsc(), M=M[free][:, free].tocsc(),
    )


# -------------------------------------------------------------------------------- cut region
@dataclass(frozen=True)
class CutRegion:
    """The boundary region where the cut's force and heat enter.

    Parameters
    ----------
    weights : ndarray, shape (N,)
        Consistent nodal weights (scalar dofs) of a unit uniform traction over the region, summing
        to 1 [-]: the load vector of a unit force, and the averaging vector of the mean
        displacement or temperature over the region.
    centroid : ndarray, shape (3,)
        Centroid of the region, workpiece frame [m].
    area : float
        Area of the region [m^2].
    """

    weights: np.ndarray
    centroid: np.ndarray
    area: float


@functools.lru_cache(maxsize=64)
def _region_cached(geometry: TBar, cut_point: tuple, cut_radius: float) -> CutRegion:
    from skfem import FacetBasis, LinearForm, asm

    mesh, sb = mesh_and_basis(geometry)
    P = np.asarray(cut_point, dtype=float)
    bf = mesh.boundary_facets()
    fc = mesh.p[:, mesh.facets[:, bf]].mean(axis=1)
    dist = np.linalg.norm(fc - P[:, None], axis=0)
    # outward unit normal of each boundary facet (from its first three vertices, a plane facet),
    # signed away from the owning element's centre; top-facing: within 45 degrees of +z
    fp = mesh.p[:, mesh.facets[:, bf]]
    n = np.cross(fp[:, 1] - fp[:, 0], fp[:, -1] - fp[:, 0], axis=0)
    owner = mesh.f2t[0, bf]
    ec = mesh.p[:, mesh.t[:, owner]].mean(axis=1)
    n *= np.sign(np.einsum("ij,ij->j", n, fc - ec)) / np.linalg.norm(n, axis=0)
    top = n[2] > math.sqrt(0.5)
    near = dist <= cut_radius
    chosen = near & top if (near & top).any() else near
    if not chosen.any():
        chosen = dist == dist.min()
    facets = bf[chosen]
    fb = FacetBasis(mesh, sb.elem, facets=facets)
    w = asm(LinearForm(lambda v, _: v), fb)
    area = float(w.sum())
    centroid = (sb.doflocs @ w) / area
    weights = w / area
    weights.flags.writeable = False  # shared by the cache
    centroid.flags.writeable = False
    return CutRegion(weights=weights, centroid=centroid, area=area)


def cut_region(geometry: TBar, cut_point, cut_radius: float) -> CutRegion:
    """The cut region: the top-facing boundary within ``cut_radius`` of the point (cached).

    Parameters
    ----------
    geometry : TBar
        Geometry [m].
    cut_point : array_like, shape (3,)
        Cut point in the workpiece frame [m].
    cut_radius : float
        Radius of the loaded region around the point [m]; the nearest facet if none is closer.

    Returns
    -------
    CutRegion

    Notes
    -----
    Without a top-facing facet near the point (a cut point on a side face), the boundary facets
    within the radius are taken; without any, the nearest facet.
    """
    P = np.asarray(cut_point, dtype=float).reshape(-1)
    _check("workpiece.cut_point", P.tolist(), P.size == 3 and bool(np.all(np.isfinite(P))), "3 finite coordinates")
    _check("workpiece.cut_radius", cut_radius, math.isfinite(cut_radius) and cut_radius > 0, "> 0 m")
    return _region_cached(geometry, tuple(float(v) for v in P), float(cut_radius))


def _load_matrix(model: ElasticModel, weights: np.ndarray) -> np.ndarray:
    """(n_free, 3): column c applies a unit force resultant in direction c over the region."""
    n = 3 * weights.size
    F = np.zeros((n, 3))
    for c in range(3):
        F[c::3, c] = weights
    return F[model.free]


# ---------------------------------------------------------------------------------- eigen
@dataclass(frozen=True, eq=False)
class _Eigen:
    omega: np.ndarray
    vectors: np.ndarray
    elapsed: float


@functools.lru_cache(maxsize=16)
def _eigen(geometry: TBar, material: Material, count: int) -> _Eigen:
    t0 = time.perf_counter()
    m = elastic_model(geometry, material)
    omega, V = lowest_modes(m.K, m.M, count)
    return _Eigen(omega=omega, vectors=V, elapsed=time.perf_counter() - t0)


def rayleigh_zeta(material: Material, omega: np.ndarray) -> np.ndarray:
    """Modal damping ratios of Rayleigh damping: alpha / (2 w) + beta w / 2 [-]."""
    omega = np.asarray(omega, dtype=float)
    return material.rayleigh_alpha / (2 * omega) + material.rayleigh_beta * omega / 2


def _rotation(rotation: float) -> np.ndarray:
    c, s = math.cos(rotation), math.sin(rotation)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def modal_form(omega: np.ndarray, shape: np.ndarray, material: Material, rotation: float = 0.0):
    """Modes in system-spec form from natural frequencies and mean modal displacements.

    Parameters
    ----------
    omega : ndarray, shape (n,)
        Natural angular frequencies, increasing [rad/s].
    shape : ndarray, shape (n, 3)
        Mean displacement of the mass-normalised modes over the cut region, workpiece frame
        [m/sqrt(kg)].
    material : Material
        Material; its Rayleigh coefficients give the damping ratios.
    rotation : float
        Angle from the tool x axis to the workpiece x axis, about z [rad].

    Returns
    -------
    modes : ModalSet
        Modes in the tool frame.
    omega : ndarray
        The natural frequencies of the modes kept [rad/s].
    shape : ndarray
        Their mean displacements [m/sqrt(kg)].

    Notes
    -----
    The modal form needs damping ratios in (0, 1): modes above the first overdamped one (high
    modes under stiffness-proportional damping) are dropped; an undamped or overdamped lowest
    mode is an input error. Modes without motion at the cut region are dropped.
    """
    amp2 = np.einsum("ij,ij->i", shape, shape)
    keep = amp2 > MIN_PARTICIPATION * amp2.max()
    omega, shape, amp2 = omega[keep], shape[keep], amp2[keep]
    zeta = rayleigh_zeta(material, omega)
    # beta K overdamps the far modes (zeta grows with w): those respond quasi-statically, far
    # above any chatter band, and have no modal form; they are dropped. An overdamped or undamped
    # mode among the lowest is a material error.
    over = zeta >= 1
    if over.any() and not over[0]:
        first = int(np.argmax(over))
        omega, shape, amp2, zeta = omega[:first], shape[:first], amp2[:first], zeta[:first]
    bad = ~((zeta > 0) & (zeta < 1))
    if bad.any():
        j = int(np.argmax(bad))
        raise InvalidInputError(
            "workpiece.material.rayleigh_alpha", [material.rayleigh_alpha, material.rayleigh_beta],
            f"Rayleigh coefficients giving damping ratios in (0, 1) (mode at {omega[j] / (2 * np.pi):.1f} Hz "
            f"gets {zeta[j]:.3g})")
    direction = (shape / np.sqrt(amp2)[:, None]) @ _rotation(rotation).T
    modes = ModalSet(
        omega_n=np.ascontiguousarray(omega),
        zeta=np.ascontiguousarray(zeta),
        stiffness=np.ascontiguousarray(omega**2 / amp2),
        direction=np.ascontiguousarray(direction),
    )
    return modes, omega, shape


def workpiece_modes(
    geometry: TBar,
    material: Material,
    cut_point=(0.0, 0.0, 0.0),
    modes_kept: int = 10,
    cut_radius: float = 0.004,
    rotation: float = 0.0,
) -> WorkpieceModes:
    """The lowest modes of the clamped workpiece, reduced to its cut point.

    Parameters
    ----------
    geometry : TBar
        Geometry [m].
    material : Material
        Material [SI]; the Rayleigh coefficients give the modal damping.
    cut_point : array_like, shape (3,)
        Cut point, workpiece frame (origin at the centre of the top face of the bar) [m].
    modes_kept : int
        Lowest modes computed [-]; modes without motion at the cut point are then dropped.
    cut_radius : float
        Radius of the loaded region around the cut point [m].
    rotation : float
        Angle from the tool x axis to the workpiece x axis (bar depth), about z [rad].

    Returns
    -------
    WorkpieceModes

    Notes
    -----
    The modal form needs damping ratios in (0, 1): modes above the first overdamped one (high
    modes under stiffness-proportional damping) are dropped; an undamped or overdamped lowest
    mode is an input error.
    """
    _check("workpiece.modes_kept", modes_kept, int(modes_kept) == modes_kept and 1 <= modes_kept <= 1000,
           "an integer in [1, 1000]")
    _check("workpiece.rotation", rotation, math.isfinite(rotation), "finite")
    t0 = time.perf_counter()
    misses = _eigen.cache_info().misses
    eig = _eigen(geometry, material, int(modes_kept))
    model = elastic_model(geometry, material)
    region = cut_region(geometry, cut_point, cut_radius)
    shape = (_load_matrix(model, region.weights).T @ eig.vectors).T  # (n, 3) workpiece frame
    modes, omega, shape = modal_form(eig.omega, shape, material, rotation)
    fresh = _eigen.cache_info().misses != misses
    return WorkpieceModes(
        modes=modes, freq=omega / (2 * np.pi), shape=shape, cut_point=region.centroid,
        dofs=int(model.K.shape[0]), elements=int(model.mesh.nelements),
        elapsed=(time.perf_counter() - t0) if fresh else 0.0,
    )


# ----------------------------------------------------------------------- direct second method
def harmonic_receptance(
    geometry: TBar,
    material: Material,
    omega,
    cut_point=(0.0, 0.0, 0.0),
    cut_radius: float = 0.004,
) -> np.ndarray:
    """Receptance at the cut point by direct solution of (K + i w C - w^2 M) u = f.

    Independent of the modal reduction (no eigenvectors, no truncation): the reference the modal
    receptance is checked against.

    Parameters
    ----------
    geometry : TBar
        Geometry [m].
    material : Material
        Material [SI].
    omega : array_like
        Angular frequencies [rad/s]; 0 gives the static compliance.
    cut_point : array_like, shape (3,)
        Cut point, workpiece frame [m].
    cut_radius : float
        Radius of the loaded region [m].

    Returns
    -------
    ndarray of complex, shape (len(omega), 3, 3)
        Mean displacement of the region per unit force resultant, workpiece frame [m/N].
    """
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    _check("omega", omega.tolist(), bool(np.all(np.isfinite(omega)) and np.all(omega >= 0)), ">= 0 rad/s")
    model = elastic_model(geometry, material)
    F = _load_matrix(model, cut_region(geometry, cut_point, cut_radius).weights)
    C = model.damping
    out = np.empty((omega.size, 3, 3), dtype=complex)
    for i, w in enumerate(omega):
        A = (model.K - w**2 * model.M + 1j * w * C).tocsc()
        U = spla.splu(A).solve(F.astype(complex))
        out[i] = F.T @ U
    return out


# ------------------------------------------------------------------------------------- wall
@dataclass(frozen=True)
class Wall:
    """Geometry of a thin wall (a rib) standing on a clamped base.

    Workpiece frame: origin at the centre of the wall's top face, z up, x along the wall's
    length, y across its thickness. The wall fills x in [-L/2, L/2], y in [-t/2, t/2],
    z in [-H, 0]; the base x in [-B_L/2, B_L/2], y in [-B_W/2, B_W/2], z in [-H - t_b, -H].

    Parameters
    ----------
    length : float
        Length L of the wall along x [m].
    height : float
        Height H of the wall above the base [m].
    thickness : float
        Thickness t of the wall along y, before any cut [m].
    base_length : float
        Length of the base along x [m]; at least ``length`` when the base has a thickness.
    base_width : float
        Width of the base along y [m]; at least ``thickness`` when the base has a thickness.
    base_thickness : float
        Thickness of the base [m]; its bottom face is clamped. 0 clamps the wall's bottom face.
    element_size : float or None
        Target element edge length [m]; None: :data:`DEFAULT_ELEMENT_SIZE`.
    """

    length: float
    height: float
    thickness: float
    base_length: float = 0.0
    base_width: float = 0.0
    base_thickness: float = 0.0
    element_size: float | None = None

    @property
    def clamp_z(self) -> float:
        """z of the clamped face [m]."""
        return -self.height - self.base_thickness


def validate_wall(g: Wall) -> None:
    """Raise :class:`InvalidInputError` unless ``g`` describes a meshable wall."""
    for name in ("length", "height", "thickness"):
        _finite_positive(f"workpiece.geometry.{name}", getattr(g, name))
    _check("workpiece.geometry.base_thickness", g.base_thickness,
           math.isfinite(g.base_thickness) and g.base_thickness >= 0, ">= 0 m")
    if g.base_thickness > 0:
        _check("workpiece.geometry.base_length", g.base_length,
               math.isfinite(g.base_length) and g.base_length >= g.length, f">= length ({g.length} m)")
        _check("workpiece.geometry.base_width", g.base_width,
               math.isfinite(g.base_width) and g.base_width >= g.thickness, f">= thickness ({g.thickness} m)")
    if g.element_size is not None:
        _finite_positive("workpiece.geometry.element_size", g.element_size)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box of material, workpiece frame [m] (lower and upper corner)."""

    lower: tuple[float, float, float]
    upper: tuple[float, float, float]

    @property
    def volume(self) -> float:
        """Volume [m^3] (0 for an empty box)."""
        return float(np.prod(np.clip(np.subtract(self.upper, self.lower), 0.0, None)))


def wall_mesh(g: Wall, boxes: tuple[Box, ...] = ()):
    """Structured hexahedral mesh of a wall on its base, conforming to ``boxes``.

    Every face of every box (clipped to the part) is a grid plane of the mesh, so that the
    material of each box is exactly a set of elements and removing it is removing elements.

    Parameters
    ----------
    g : Wall
        Geometry [m].
    boxes : tuple of Box
        Boxes whose faces the mesh follows (material cut by passes) [m].

    Returns
    -------
    skfem.MeshHex
    """
    from skfem import MeshHex

    validate_wall(g)
    h = DEFAULT_ELEMENT_SIZE if g.element_size is None else g.element_size
    L, H, t, tb = g.length, g.height, g.thickness, g.base_thickness
    BL = max(g.base_length, L) if tb > 0 else L
    BW = max(g.base_width, t) if tb > 0 else t
    lo, hi = np.array([-BL / 2, -BW / 2, -H - tb]), np.array([BL / 2, BW / 2, 0.0])
    extra = [[], [], []]
    for b in boxes:
        for c in range(3):
            extra[c] += [float(np.clip(v, lo[c], hi[c])) for v in (b.lower[c], b.upper[c])]
    # planes closer than a micrometre to another are the same plane
    breaks = []
    for c, base in enumerate(([-BL / 2, -L / 2, L / 2, BL / 2], [-BW / 2, -t / 2, t / 2, BW / 2], [-H - tb, -H, 0.0])):
        pts = np.unique(np.round(np.asarray(base + extra[c]), 9))
        breaks.append([float(v) for v in pts])
    x, y, z = (_axis(b, h) for b in breaks)
    mesh = MeshHex.init_tensor(x, y, z)
    c = mesh.p[:, mesh.t].mean(axis=1)
    outside = (c[2] > -H) & ((np.abs(c[0]) > L / 2) | (np.abs(c[1]) > t / 2))
    if outside.any():
        mesh = mesh.remove_elements(np.nonzero(outside)[0])
    _check("workpiece.geometry.element_size", h, mesh.nelements <= MAX_ELEMENTS,
           f"a mesh of at most {MAX_ELEMENTS} elements (a larger element size)")
    return mesh


#: modes found per shift of the spectrum slicing in :func:`lowest_modes`
SLICE_MODES = 120
#: vectors per block of the block Lanczos iteration of one slice
LANCZOS_BLOCK = 24
#: relative residual of a Ritz pair of the shift-inverted operator accepted as converged: the
#: eigenvalue error is about its square, below 1e-12 relative
LANCZOS_TOL = 1e-8


@dataclass(frozen=True, eq=False)
class _Factor:
    """K - sigma M factorised with symmetric (diagonal) pivoting: an LDL^T in LU form."""

    sigma: float
    lu: object
    #: eigenvalues below sigma (Sylvester's law of inertia: negative pivots of D), or -1 when
    #: the factorisation pivoted off the diagonal and the count is not known
    below: int


def _factor(K, M, sigma: float, pivoting: bool = False) -> _Factor:
    """Sparse factorisation of K - sigma M and the number of eigenvalues below sigma.

    A fill-reducing symmetric ordering and diagonal pivots only: for the symmetric pencil this is
    an LDL^T factorisation, whose negative pivots count the eigenvalues below sigma (Sylvester),
    and it keeps the fill of the positive definite K. Threshold pivoting (SuperLU's default,
    ``pivoting``: the fallback when a pivot grows too small for the diagonal one to be accurate)
    fills an indefinite K - sigma M eight times more and takes fifty times longer on the 140 mm
    T-bar.
    """
    A = sp.csc_matrix(K - sigma * M) if sigma != 0.0 else sp.csc_matrix(K)
    if pivoting:
        lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
    else:
        lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True, "Equil": False})
    symmetric = bool(np.array_equal(lu.perm_r, lu.perm_c))
    below = int(np.count_nonzero(lu.U.diagonal() < 0)) if symmetric else -1
    return _Factor(sigma=float(sigma), lu=lu, below=below)


def _m_orthonormal(X: np.ndarray, MX: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Q, M Q and R with X = Q R and Q^T M Q = I, from X and M X (Cholesky QR, twice for
    orthogonality to rounding; M Q follows from M X without another sparse product)."""
    R = np.eye(X.shape[1])
    for _ in range(2):
        G = X.T @ MX
        C = np.linalg.cholesky(0.5 * (G + G.T)).T  # upper triangular, G = C^T C
        X = sla.solve_triangular(C, X.T, trans="T").T
        MX = sla.solve_triangular(C, MX.T, trans="T").T
        R = C @ R
    return X, MX, R


def _shift_invert(K, M, sigma: float, k: int, factor: _Factor | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` eigenpairs nearest ``sigma`` by block shift-invert Lanczos, mass-normalised.

    The operator (K - sigma M)^-1 M is self-adjoint in the M inner product; its eigenvalues
    theta = 1 / (lambda - sigma) are largest in modulus for the lambda nearest sigma. A block
    Lanczos basis (blocks of :data:`LANCZOS_BLOCK` vectors from a fixed start block, so that a
    state gives the same modes run after run; a block resolves eigenvalues of that multiplicity)
    is fully reorthogonalised (twice, in blocks: matrix products, not vector loops) and grown
    until the ``k`` Ritz pairs of largest |theta| have a relative residual below
    :data:`LANCZOS_TOL` (Grimes, Lewis & Simon 1994, the shifted block Lanczos of structural
    codes). All the leading pairs converged by then are returned, which may be more than ``k``;
    if the basis reaches its largest size first, fewer (the slicing copes with either: a slice
    is the set of eigenvalues nearest its shift, whatever its size).

    Returns
    -------
    lam : ndarray
        Eigenvalues w^2, nearest ``sigma`` first [rad^2/s^2].
    vectors : ndarray, shape (n, len(lam))
        Mass-normalised eigenvectors.
    """
    f = _factor(K, M, sigma) if factor is None else factor
    M = sp.csr_matrix(M)
    n = K.shape[0]
    b = min(LANCZOS_BLOCK, max(k, 4), n // 4)
    size = max(min(n - b, 4 * k + 4 * b + 100), b)  # largest basis
    V = np.empty((n, size))
    MV = np.empty((n, size))  # M V: the M inner products without sparse products
    T = np.zeros((size + b, size + b))  # the projected operator V^T M OP V (block tridiagonal)
    X = np.random.default_rng(12345).standard_normal((n, b))
    Q, MQ, _ = _m_orthonormal(X, M @ X)
    j = 0
    while True:
        V[:, j:j + b] = Q
        MV[:, j:j + b] = MQ
        W = f.lu.solve(MQ)
        for _ in range(2):  # full reorthogonalisation, repeated once (Daniel et al. 1976)
            H = MV[:, :j + b].T @ W
            W -= V[:, :j + b] @ H
            T[:j + b, j:j + b] += H
        J = j + b
        try:
            Q, MQ, R = _m_orthonormal(W, M @ W)
            invariant = False
        except np.linalg.LinAlgError:  # the basis spans an invariant subspace: its pairs are exact
            R, invariant = np.zeros((b, b)), True
        if invariant or (J >= k and ((J - k) // b % 2 == 0 or J + b > size)):
            S = 0.5 * (T[:J, :J] + T[:J, :J].T)
            theta, Y = sla.eigh(S)
            near = np.argsort(-np.abs(theta))
            theta, Y = theta[near], Y[:, near]
            res = np.linalg.norm(R @ Y[J - b:J], axis=0) / np.abs(theta)
            ok = res <= LANCZOS_TOL
            # the leading pairs that converged: at least the k wanted once done, and every
            # further one nearest sigma that converged with them (they cost nothing more)
            m = J if ok.all() else int(np.argmin(ok))
            if m >= k or invariant or J + b > size:
                theta, Y = theta[:m], Y[:, :m]
                break
        T[J:J + b, j:J] = R
        j = J
    return f.sigma + 1.0 / theta, V[:, :J] @ Y


#: largest relative residual |K u - lambda M u| / |K u| of a mode accepted from a slice without
#: refactorising with pivoting (converged pairs reach 1e-11 to 2e-6: the Lanczos residual's high
#: frequency content is amplified by K; a spoilt solve is off by far more)
MAX_RESIDUAL = 1e-4


def _residual(K, M, lam: np.ndarray, U: np.ndarray) -> float:
    """Largest relative residual of the eigenpairs (lam, U) of K u = lam M u [-]."""
    if lam.size == 0:
        return 0.0
    KU = K @ U
    return float(np.max(np.linalg.norm(KU - (M @ U) * lam, axis=0) / np.linalg.norm(KU, axis=0)))


#: eigenvalues closer than this (relative) are one cluster: no inertia check is placed between them
CLUSTER = 1e-5


def lowest_modes(K: sp.spmatrix, M: sp.spmatrix, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The lowest ``count`` modes of K phi = w^2 M phi, mass-normalised.

    Up to :data:`SLICE_MODES` modes come from one block shift-invert Lanczos run about zero
    (:func:`_shift_invert`). More are found by spectrum slicing: each further run about a shift
    sigma above the modes found so far returns the modes nearest sigma, i.e. every eigenvalue
    within a distance r of it; as long as sigma - r lies at or below the highest eigenvalue
    already found, no eigenvalue between the slices is missed (the next shift is placed so, and a
    slice that does not reach down is repeated with a lower shift). Each slice costs one sparse
    factorisation and a short Lanczos run instead of one Lanczos basis of twice ``count``
    vectors. Completeness is then proved, not assumed: the factorisation of K - sigma M at every
    shift counts the eigenvalues below it (Sylvester's law of inertia), and the modes found
    below each shift, and below a last shift just above the highest mode returned, must match
    those counts.

    Returns
    -------
    omega : ndarray
        Natural angular frequencies, increasing [rad/s].
    vectors : ndarray, shape (n, count)
        Mass-normalised mode shapes.
    """
    n = K.shape[0]
    if n <= 600:
        k = min(count, n)
        w2, V = sla.eigh(K.toarray(), M.toarray(), subset_by_index=[0, k - 1])
    else:
        count = min(count, n - 2)
        w2, V = _shift_invert(K, M, 0.0, min(count, SLICE_MODES))
        if w2.size == 0:
            raise RuntimeError("the shift-invert Lanczos iteration did not converge on the lowest mode")
        order = np.argsort(w2)
        w2, V = w2[order], V[:, order]
        counts = []  # (shift, eigenvalues below it)
        while w2.size < count:
            top = w2[-1]
            k = min(SLICE_MODES, n - 2)
            # the eigenvalues crowd with frequency: the local spacing of the highest ones found
            m = min(max(k // 2, 2), w2.size)
            spacing = (w2[-1] - w2[-m]) / (m - 1)
            step = 0.4 * k * spacing  # the slice spans about k spacings around its shift
            for _ in range(20):
                f = _factor(K, M, top + step)
                e, U = _shift_invert(K, M, f.sigma, k, f)
                if _residual(K, M, e, U) > MAX_RESIDUAL:
                    # a small pivot spoilt the diagonally pivoted solve: pivot for stability
                    f = _factor(K, M, f.sigma, pivoting=True)
                    e, U = _shift_invert(K, M, f.sigma, k, f)
                if e.size and e.min() <= top * (1 + 1e-9):
                    break
                step *= 0.5  # the slice did not reach down to the modes found: shift lower
            else:
                raise RuntimeError("spectrum slicing did not close the gap above the modes found")
            counts.append((f.sigma, f.below))
            new = e > top * (1 + 1e-9)
            # the slice's upper part may be incomplete (the nearest k lie on both sides): keep
            # only what lies below the slice's mirror of its lowest eigenvalue
            reach = f.sigma + (f.sigma - e.min())
            new &= e <= reach
            order = np.argsort(e[new])
            w2 = np.concatenate([w2, e[new][order]])
            V = np.concatenate([V, U[:, new][:, order]], axis=1)
        # the last check: a shift in the first gap above the highest mode returned (past the
        # cluster of near-equal ones it may belong to, e.g. the two bending modes of a square
        # column), else just below that cluster. A shift on top of an eigenvalue leaves a pivot
        # of either sign, whose count proves nothing: such shifts are not checked.
        order = np.argsort(w2)
        w2, V = w2[order], V[:, order]
        j = count - 1
        while j + 1 < w2.size and w2[j + 1] <= w2[j] * (1 + CLUSTER):
            j += 1
        if j + 1 < w2.size:
            sigma, above = 0.5 * (w2[j] + w2[j + 1]), w2[j + 1]
        else:
            i = count - 1
            while i > 0 and w2[i - 1] >= w2[i] * (1 - CLUSTER):
                i -= 1
            sigma, above = w2[i] * (1 - 10 * CLUSTER), w2[i]
        counts.append((sigma, _factor(K, M, sigma).below))
        for sigma, below in counts:
            safe = bool(np.all(np.abs(w2 - sigma) > CLUSTER * sigma))
            if below >= 0 and safe and sigma <= above and int(np.count_nonzero(w2 < sigma)) != below:
                raise RuntimeError(
                    f"spectrum slicing found {int(np.count_nonzero(w2 < sigma))} modes below "
                    f"{math.sqrt(sigma) / (2 * math.pi):.1f} Hz, the factorisation counts {below}")
        w2, V = w2[:count], V[:, :count]
    order = np.argsort(w2)
    w2, V = w2[order], V[:, order]
    _check("workpiece", "mesh", bool(np.all(w2 > 0)), "a clamped body (positive eigenvalues)")
    return np.sqrt(w2), V


@dataclass(frozen=True)
class Contact:
    """The region of the current part's boundary that the tool engages.

    Parameters
    ----------
    normal_axis : int
        Axis of the outward normal of the engaged face (1: y for a wall's side face) [-].
    normal_sign : int
        +1 or -1: which way the engaged face looks.
    center : tuple of 3 float
        Tool centre at the station: x along the path; the facets within ``radius`` of it in the
        plane of the face are loaded [m].
    radius : float
        Half length of the contact along the path [m].
    z_range : tuple of 2 float
        Engaged height (lowest, highest z) [m].
    """

    normal_axis: int
    normal_sign: int
    center: tuple[float, float, float]
    radius: float
    z_range: tuple[float, float]


def _state_matrices(g: Wall, material: Material, mesh):
    from skfem import Basis, BilinearForm, ElementHex2
    from skfem.helpers import dot
    from skfem.models.elasticity import linear_elasticity

    # only the numbering and the node locations are used: the element matrices come from the
    # shape cache of :func:`assemble`, so one quadrature point suffices here
    sb = Basis(mesh, ElementHex2(), intorder=1)
    E, nu = material.youngs_modulus, material.poisson_ratio
    lam = E * nu / ((1 + nu) * (1 - 2 * nu))
    mu = E / (2 * (1 + nu))
    rho = material.density

    @BilinearForm
    def mass(u, v, w):
        return rho * dot(u, v)

    K, M = assemble(mesh, sb, (linear_elasticity(lam, mu), mass), vector=True, key=("elastic", lam, mu, rho))
    tol = 1e-9 * max(g.height, g.length)
    clamped = np.nonzero(np.abs(sb.doflocs[2] - g.clamp_z) < tol)[0]
    _check("workpiece.geometry", "mesh", clamped.size > 0, "a mesh with a clamped face")
    fixed = (3 * clamped[:, None] + np.arange(3)[None, :]).ravel()
    free = np.setdiff1d(np.arange(K.shape[0]), fixed)
    return sb, free, K[free][:, free].tocsc(), M[free][:, free].tocsc()


def _contact_weights(mesh, sb, contact: Contact) -> tuple[np.ndarray, np.ndarray]:
    """Nodal weights (summing to 1) of a uniform traction over the engaged facets, and their
    centroid [m]."""
    from skfem import ElementHex2, FacetBasis, LinearForm, asm

    bf = mesh.boundary_facets()
    fp = mesh.p[:, mesh.facets[:, bf]]
    fc = fp.mean(axis=1)
    axis = np.argmin(np.ptp(fp, axis=1), axis=0)
    owner = mesh.f2t[0, bf]
    ec = mesh.p[:, mesh.t[:, owner]].mean(axis=1)
    sign = np.sign(fc[axis, np.arange(bf.size)] - ec[axis, np.arange(bf.size)])
    facing = (axis == contact.normal_axis) & (sign == contact.normal_sign)
    z0, z1 = contact.z_range
    engaged = facing & (fc[2] >= z0 - 1e-12) & (fc[2] <= z1 + 1e-12)
    along = np.abs(fc[0] - contact.center[0])
    _check("toolpath", list(contact.center), bool(engaged.any()), "a station whose tool engages a face of the part")
    near = engaged & (along <= contact.radius)
    if not near.any():  # elements longer than the contact: the nearest engaged column of facets
        near = engaged & np.isclose(along, along[engaged].min())
    fb = FacetBasis(mesh, ElementHex2(), facets=bf[near])
    w = asm(LinearForm(lambda v, _: v), fb)
    area = float(w.sum())
    return w / area, (sb.doflocs @ w) / area


@dataclass(frozen=True)
class StateModes:
    """Modes of one in-process state of a part, reduced at the tool's contact.

    Parameters
    ----------
    modes : ModalSet
        Modes in the tool frame.
    freq : ndarray
        Natural frequencies of the modes kept, at the contact [Hz].
    all_freq : ndarray
        The lowest natural frequencies of the state, whether or not they move at the contact
        [Hz].
    contact_point : ndarray, shape (3,)
        Centroid of the loaded facets, workpiece frame [m].
    removed_volume : float
        Volume of the elements removed [m^3].
    elements, dofs : int
        Elements and free degrees of freedom of the state's mesh.
    """

    modes: ModalSet
    freq: np.ndarray
    all_freq: np.ndarray
    contact_point: np.ndarray
    removed_volume: float
    elements: int
    dofs: int


def in_process_modes(
    g: Wall,
    material: Material,
    removed: tuple[Box, ...],
    contact: Contact,
    mesh=None,
    modes_kept: int = 8,
    rotation: float = 0.0,
) -> StateModes:
    """Modes of the wall with the material of ``removed`` cut away (element removal).

    The part's mesh conforms to every box that any state removes (``mesh``, from
    :func:`wall_mesh` with all the boxes of a tool path), so the state is the mesh minus the
    elements whose centres lie in a removed box: no remeshing, and the same elements (with the
    same element matrices) in every state.

    Parameters
    ----------
    g : Wall
        Geometry before the cut [m].
    material : Material
        Material [SI].
    removed : tuple of Box
        Material cut before this state [m].
    contact : Contact
        Where the tool engages the state's boundary.
    mesh : skfem.MeshHex, optional
        The conforming mesh of the whole path; None meshes the wall conforming to ``removed``.
    modes_kept : int
        Lowest modes computed [-].
    rotation : float
        Angle from the tool x axis (the feed) to the workpiece x axis, about z [rad].

    Returns
    -------
    StateModes
    """
    return in_process_basis(g, material, removed, contact, mesh, modes_kept, rotation).state


@dataclass(frozen=True, eq=False)
class StateBasis:
    """A state's modes with the mode shapes over the whole part, to carry a vibration from one
    state to the next (:func:`project_modal_state`).

    Parameters
    ----------
    state : StateModes
        The modes reduced at the contact.
    dof_keys : ndarray of int64, shape (n_free, 4)
        For each free degree of freedom: its node location in nanometres and its component, the
        same in every state of one mesh.
    vectors : ndarray, shape (n_free, n_kept)
        Mass-normalised shapes of the modes of ``state.modes``, in their order.
    mass : scipy.sparse.csc_matrix
        Mass matrix on the free degrees of freedom [kg].
    amplitude : ndarray, shape (n_kept,)
        |phi_j(P)|, the mean modal displacement at the contact [m/sqrt(kg)]: the modal coordinate
        of the reduced mode j is q_j = |phi_j(P)| eta_j with eta_j the mass-normalised one.
    """

    state: StateModes
    dof_keys: np.ndarray
    vectors: np.ndarray
    mass: sp.csc_matrix
    amplitude: np.ndarray


def location_keys(points: np.ndarray) -> np.ndarray:
    """Integer keys of node locations (rounded to a nanometre), comparable between meshes."""
    return np.round(np.asarray(points).T * 1e9).astype(np.int64)


@dataclass(frozen=True, eq=False)
class SolvedState:
    """The modes of one in-process state over the whole part, before any reduction.

    Parameters
    ----------
    mesh : skfem.MeshHex
        The state's mesh (the path mesh minus the removed elements).
    basis : skfem.Basis
        Its scalar quadratic basis (node numbering and locations).
    free : ndarray of int
        Vector degrees of freedom off the clamped face.
    mass, stiffness : scipy.sparse.csc_matrix
        Mass [kg] and stiffness [N/m] matrices on them.
    omega : ndarray
        The lowest natural angular frequencies [rad/s].
    vectors : ndarray, shape (n_free, n)
        Their mass-normalised shapes.
    removed_volume : float
        Volume of the removed elements [m^3].
    """

    mesh: object
    basis: object
    free: np.ndarray
    mass: sp.csc_matrix
    stiffness: sp.csc_matrix
    omega: np.ndarray
    vectors: np.ndarray
    removed_volume: float


def solve_state(g: Wall, material: Material, removed: tuple[Box, ...], mesh=None, modes_kept: int = 8) -> SolvedState:
    """The lowest modes of the wall with the material of ``removed`` cut away (element removal);
    arguments as for :func:`in_process_modes`."""
    _check("workpiece.modes_kept", modes_kept, int(modes_kept) == modes_kept and 1 <= modes_kept <= 1000,
           "an integer in [1, 1000]")
    full = wall_mesh(g, removed) if mesh is None else mesh
    c = full.p[:, full.t].mean(axis=1)
    gone = np.zeros(full.nelements, dtype=bool)
    for b in removed:
        gone |= np.all((c >= np.asarray(b.lower)[:, None]) & (c <= np.asarray(b.upper)[:, None]), axis=0)
    corners = full.p[:, full.t]
    vol = np.prod(np.ptp(corners, axis=1), axis=0)
    state = full.remove_elements(np.nonzero(gone)[0]) if gone.any() else full
    sb, free, K, M = _state_matrices(g, material, state)
    omega, V = lowest_modes(K, M, int(modes_kept))
    return SolvedState(mesh=state, basis=sb, free=free, mass=M, stiffness=K, omega=omega, vectors=V,
                       removed_volume=float(vol[gone].sum()))


def contact_weights(solved: SolvedState, contact: Contact) -> np.ndarray:
    """Nodal weights (scalar nodes of the state, summing to 1) of a uniform load over the
    contact: the mean of a nodal field over the contact is ``weights @ field``."""
    return _contact_weights(solved.mesh, solved.basis, contact)[0]


def reduce_state(solved: SolvedState, material: Material, contact: Contact, rotation: float = 0.0) -> StateBasis:
    """The modes of a solved state reduced at the tool's contact, with what carrying a vibration
    to the next state needs."""
    weights, centroid = _contact_weights(solved.mesh, solved.basis, contact)
    F = np.zeros((3 * weights.size, 3))
    for k in range(3):
        F[k::3, k] = weights
    omega, free = solved.omega, solved.free
    shape = (F[free].T @ solved.vectors).T
    modes, kept_omega, kept_shape = modal_form(omega, shape, material, rotation)
    kept = np.flatnonzero(np.isin(omega, kept_omega))
    # vector dof 3 i + c sits at scalar node i (the numbering of _state_matrices)
    locs = location_keys(solved.basis.doflocs)
    dof_keys = np.concatenate([np.repeat(locs, 3, axis=0), np.tile(np.arange(3), locs.shape[0])[:, None]], axis=1)
    state = StateModes(
        modes=modes, freq=kept_omega / (2 * np.pi), all_freq=omega / (2 * np.pi),
        contact_point=centroid, removed_volume=solved.removed_volume,
        elements=int(solved.mesh.nelements), dofs=int(free.size),
    )
    return StateBasis(
        state=state, dof_keys=dof_keys[free], vectors=np.ascontiguousarray(solved.vectors[:, kept]),
        mass=solved.mass, amplitude=np.sqrt(np.einsum("ij,ij->i", kept_shape, kept_shape)),
    )


def in_process_basis(
    g: Wall,
    material: Material,
    removed: tuple[Box, ...],
    contact: Contact,
    mesh=None,
    modes_kept: int = 8,
    rotation: float = 0.0,
) -> StateBasis:
    """:func:`in_process_modes` with the mode shapes over the part (same arguments)."""
    return reduce_state(solve_state(g, material, removed, mesh, modes_kept), material, contact, rotation)


def project_modal_state(old: StateBasis, new: StateBasis, q: np.ndarray) -> np.ndarray:
    """Carry a modal state from one in-process state of a part to the next.

    The displacement (and velocity) field of the old state, u = sum_j phi_j q_j / |phi_j(P)|, is
    taken over to the new state's degrees of freedom at the same node locations (the material
    removed between the states takes its share with it), and projected onto the new state's
    mass-normalised modes, eta_k = phi_k^T M u; the reduced coordinates are q_k = |phi_k(P')| eta_k
    at the new contact P'. With the same state on both sides it returns ``q`` (to round-off);
    the part of the field outside the modes kept is lost.

    Parameters
    ----------
    old, new : StateBasis
        The two states, of the same path mesh.
    q : ndarray, shape (n_old, 2)
        Displacement [m] and velocity [m/s] of each reduced mode of the old state.

    Returns
    -------
    ndarray, shape (n_new, 2)
    """
    eta = np.asarray(q, dtype=float) / old.amplitude[:, None]
    u_old = old.vectors @ eta
    index = {tuple(k): i for i, k in enumerate(old.dof_keys.tolist())}
    src = np.array([index.get(tuple(k), -1) for k in new.dof_keys.tolist()], dtype=np.int64)
    u_new = np.zeros((new.dof_keys.shape[0], 2))
    ok = src >= 0
    u_new[ok] = u_old[src[ok]]
    eta_new = new.vectors.T @ (new.mass @ u_new)
    return np.ascontiguousarray(eta_new * new.amplitude[:, None])
