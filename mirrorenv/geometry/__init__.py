"""Layer 1, meshes: analytic shapes and tessellation (``shapes``), Newell's teapot from
its Bezier patches (``teapot``)."""
