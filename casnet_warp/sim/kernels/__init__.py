"""Warp kernels of the project's own simulator (private; the simulators are
:class:`casnet_warp.sim.warp_backend.WarpSimulator` and
:class:`casnet_warp.sim.warp_legged.LeggedWarpSimulator`).

One module per stage, as MuJoCo Warp lays out its sources:

=============== =========================================================================
``types``       scalar types, the model structs (fixed base, legged), ``K`` links per leg
``linalg``      Cholesky solves: dense (fixed base), 6 x 6, block-arrow (legged)
``dynamics``    link rotations; one body's spatial algebra; mass matrix and bias forces of
                fixed-base trees (3-D and planar) and of a floating base with legs;
                MuJoCo's position integration; link frames and tip sites
``contact``     smooth sphere-plane contact (normal force, implicit friction)
``constraints`` joint limits and friction loss: MuJoCo's rows (per hinge and per world)
                and their exact solve
``step``        the step kernel shared by both builders (with its guarded physics step);
                its load and store and the joints' actuator and spring forces, one
                implementation for both layouts (``joints``: links or slots); actuation,
                the health check, FTZ mode
``fixed``       :func:`fixed.build`: the kernels of one fixed-base configuration
``legged``      :func:`legged.build`: the kernels of one legged configuration
=============== =========================================================================

Building blocks are *cached factories*: ``linalg.dense(dtype, n)``, ``dynamics.tree(dtype,
n)``, ``step.joints(dtype, legged, size)`` and the like return a namespace of Warp functions
generated once per (dtype, size) and shared by every kernel module that uses them. A builder
(``fixed.build``, ``legged.build``) holds only what depends on its configuration (integrator,
adjoints): the stage dynamics, the physics step and the kernels, all of one configuration in
one Warp module (``casnet_warp_sim_float32_n5_RK4_fwd``, ...); Warp compiles the functions
those kernels reference into that module, under its options (``max_unroll`` of the legged
modules applies to the shared functions too). Inner functions call the building blocks
through their namespaces (``_la.chol(...)``, ``_tree.mass_bias(...)``): Warp's code
generation resolves attribute access on a closure variable, and ``wp.static`` of an
attribute (``wp.static(ns.N)``), though not of a namespace itself.

Rules every kernel here follows:

* one thread per world; worlds of different sizes share a launch: loops over links, legs
  and slots are unrolled at code generation (``wp.static``) over the compile-time maximum
  and guarded by the world's own size. Unrolled loops are what make ``wp.Tape`` gradients
  exact: Warp does not differentiate loop-carried variables of runtime loops (loops that
  need no gradient, e.g. the active-set search, stay runtime loops);
* why calls pass arrays instead of the model struct: a Warp struct argument is passed by
  value, so each call of a non-inlined function that takes the model copies the whole
  struct (2.6 KB of array descriptors for the fixed-base model), four times per RK4 step
  and again in the adjoints. The heavy dynamics terms therefore take the arrays they read
  (``dynamics.tree``'s ``terms``); functions that take the struct are inlined
  (``@wp.func(inline=True)``: the stage dynamics, the physics step and the thin wrappers
  that unpack the struct) or run once per step. Functions bind each struct field they
  read to a local once (``damping = m.damping``): the adjoint then stores one adjoint
  struct field per array instead of one per access;
* active sets of the constraint problem are ``wp.vec3i`` bit masks (limit active, friction
  at ``+floss``, at ``-floss``; bit ``i``: row ``i``), for both builders;
* ``benchmarks/kernel_identity.py`` checks that a change to these files leaves states and
  gradients bit-identical.
"""
