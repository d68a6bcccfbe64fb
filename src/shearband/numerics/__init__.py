"""The numerical machinery the methods in :mod:`shearband.solvers` are built from.

Private modules, no public names: the methods are the API. Nothing here imports a method.

- ``_radial``: the coordinate r = t^q and the truncation bound every method shares;
- ``_chebyshev``: Clenshaw-Curtis nodes, weights, integration, differentiation, interpolation;
- ``_levels``: adaptive node counts and the Chebyshev coefficient-tail error estimate;
- ``_coupled``: the coupled-density rate operator on Chebyshev nodes (spectral, picard);
- ``_newton``: the collocation Newton iteration, analytic Jacobian and LAPACK LU (spectral);
- ``_ode``: the radial ODE and its tolerance-refinement loop (scipy_ivp, diffrax);
- ``_shooting``: diffrax shooting with optimistix for the coupled density (diffrax);
- ``_relaxation``: the finite-volume grid and PDE of the transient equation (pypde, relax);
- ``_stack``, ``_batch``: stacks of models solved at once and their batched results (sweeps);
- ``_output``: the output grid, band radii and the assembly of a :class:`~shearband.Solution`.
"""
