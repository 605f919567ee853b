"""Status codes returned by the stability kernels (:mod:`.linalg`, :mod:`.discretization`,
:mod:`.floquet`)."""

#: the kernel did what was asked
OK = 0
#: Arnoldi did not reach its tolerance (its best estimate is returned)
NOT_CONVERGED = 1
#: the Hessenberg QR iteration did not converge
QR_FAILED = 2
#: the map overflows double precision (violently unstable: the spectral radius is reported as inf)
OVERFLOW = 3
#: the implicit step of the full-discretization is singular (time step far too large)
SINGULAR = 4
