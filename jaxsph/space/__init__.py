"""The space discretisation: fixed particle sets, kernels, ghost boundaries, offset-stencil
neighbourhoods, pair weights and the pair sums built from them, and the second-order
reconstruction to pair midpoints. Nothing here knows a scheme: schemes (:mod:`jaxsph.schemes`)
are built on top of these pieces."""
