"""Layer 2, rendering with Mitsuba: plugin loading per variant (``registry``), plugin
property getters (``props``), the environment-emitter base and scene bounds
(``envemitter``), reflection, refraction, MIS and direct lighting (``lighting``), scene
loading and rendering (``renderer``), film sums in a fixed order (``determinism``), ray
batches (``tracing``) and camera and view math (``views``). The plugins under
``plugins/`` sit in this layer too."""
