"""The compiled kernels (private): the rod's equations integrated by DOP853, the direct
stability test's conjugate-point sweep and the writhe sums, in numba; their ahead-of-time
build and numba's cache. The rest of valrod calls them through ``valrod.kernels.compiled``.
"""
