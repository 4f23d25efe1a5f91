"""pfmocap: markerless multi-camera motion capture of people interacting with their environment.

The data flow, one subpackage per stage (imports only point down this list)::

    io, cameras   session folders, joint tables, calibrated views
    body          articulated model: skeleton + DOFs, kinematics, surface, sizes, BVH
    render        projected body parts -> silhouettes (reference and fast span paths)
    observe       foreground masks, blocking layer, silhouette/appearance likelihoods
    sampling      particle filter strategies over (P, D) pose arrays (knows no bodies)
    tracking      the tracker that ties a session, a body and a sampler together
    synth, evaluate, export, viz, bench, cli   on top
"""

__version__ = "0.1.0"

from pfmocap._threads import default_wait_policy as _default_wait_policy

_default_wait_policy()  # before numba starts its OpenMP threads
