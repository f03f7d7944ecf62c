<!-- A diamond and a crystal ball in a real HDRI: dispersion seen through glass. A round
     brilliant (meshes/diamond.ply: 57 flat facets, Tolkowsky's proportions) of
     `glass` with the `diamond` Sellmeier coefficients (n_d = 2.4175, dispersion
     n_F - n_C = 0.026) and a crystal ball of BK7 (n_d = 1.5168, a third of diamond's
     dispersion), in a photo studio (Poly Haven "studio", CC0) whose small bright lamps
     show the "fire": in a spectral variant each refraction bends every wavelength by
     its own index, so the lamps seen through the stones split into colours (the ball
     shows the studio upside down with coloured fringes along bright edges).
         mirrorenv render scenes/diamond.xml -o diamond.png -m llvm_ad_spectral

     In an RGB variant each channel refracts by its own index (averaged over the
     channel's response): the fire in three colours; eta_diamond/eta_ball may be any
     glass name or number.

     Integrator: everything seen here is the environment through chains of Dirac
     reflections and refractions (E S* L paths), which camera-side tracing renders
     exactly: the project's `mirror` (the default) keeps the wavelength a path chose
     at its first refraction and splits the wavelengths apart in its ray tree, where
     stock `path` (-D integrator=path, the same paths) draws a wavelength again at every
     crossing and turns the fire into coloured fireflies. No caustics are asked for
     (there is no diffuse surface), so light tracing is not needed.
     Parameters: res (width = height), spp, integrator, envmap, eta_diamond, eta_ball
     (glass names or numbers).
-->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="200"/>
    <default name="integrator" value="mirror"/>
    <default name="envmap" value="hdri/studio.exr"/>
    <default name="eta_diamond" value="diamond"/>
    <default name="eta_ball" value="bk7"/>

    <integrator type="$integrator">
        <integer name="max_depth" value="24"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="34"/>
        <transform name="to_world">
            <lookat origin="0.1, 2.6, 5.4" target="0.15, 0.05, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <emitter type="envmap" id="env">
        <string name="filename" value="$envmap"/>
        <transform name="to_world">
            <rotate y="1" angle="120"/>
        </transform>
    </emitter>

    <!-- The brilliant, table tilted a little towards the camera. -->
    <shape type="ply" id="diamond">
        <string name="filename" value="meshes/diamond.ply"/>
        <boolean name="face_normals" value="true"/>
        <transform name="to_world">
            <scale value="0.85"/>
            <rotate x="1" angle="25"/>
            <translate x="-0.8" y="0.25" z="0.4"/>
        </transform>
        <bsdf type="glass">
            <string name="eta" value="$eta_diamond"/>
        </bsdf>
    </shape>

    <shape type="sphere" id="crystal_ball">
        <point name="center" x="1.3" y="0.2" z="-0.5"/>
        <float name="radius" value="0.9"/>
        <bsdf type="glass">
            <string name="eta" value="$eta_ball"/>
        </bsdf>
    </shape>
</scene>
