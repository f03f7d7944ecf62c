<!-- Newton's prism: a collimated beam of white light through an equilateral prism of
     dense flint glass (Schott SF11, n_d = 1.785, the `glass` BSDF's `sf11` Sellmeier
     coefficients) fans out into a spectrum on a white diffuse screen, red bent least,
     violet most (lecture, refraction: Snell's law with an index that depends on the
     wavelength). Render it in a spectral variant:
         mirrorenv render scenes/prism.xml -o prism.png -m llvm_ad_spectral
     In an RGB variant the glass refracts each colour channel by its own index (the
     index averaged over the channel's response): the beam fans out into three
     overlapping bands, red, green and blue, the RGB picture of the spectrum.
     -D dispersion=off gives every channel the d-line index: a white slit.

     Which integrator renders this honestly: the spectrum on the screen is a caustic,
     light that reached a diffuse surface through a chain of Dirac (delta) refractions
     from a collimated beam (a `directionalarea` emitter: a slit emitting along its
     normal only). Camera-side integrators cannot find it: `mirror` (Whitted) traces
     from the camera to the screen and then asks for direct light, which reaches the
     screen only through the prism, and stock `path` would have to hit a delta
     emitter through two delta refractions by BSDF sampling, probability zero. Stock
     `ptracer` (light tracing, Veach 1997) starts at the emitter, follows the beam
     through the prism (glass samples one wavelength per refraction: hero-wavelength
     sampling) and connects each screen hit to the camera: the right tool for a
     caustic. The prism itself appears dark: it is seen only through Dirac chains
     from the camera, which light tracing cannot connect. (Looking *through* glass at
     an environment, the camera-side view, is scenes/diamond.xml.)

     Layout: prism axis along z, apex up; the beam enters the left face at the minimum
     deviation angle of the d line (63.2 deg incidence), deviated by 66.4 deg onto a
     screen 4 units away; the visible spectrum spans ~5.5 deg (~0.4 units). A dim lamp
     above lights the screen a little so that it shows.
     Parameters: res (width), spp, integrator (default ptracer), eta (a glass name or
     a number), dispersion (on/off), beam (radiance of the beam), lamp (radiance of
     the lamp).
-->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="200"/>
    <default name="integrator" value="ptracer"/>
    <default name="eta" value="sf11"/>
    <default name="dispersion" value="on"/>
    <default name="beam" value="400"/>
    <default name="lamp" value="0.15"/>

    <integrator type="$integrator">
        <integer name="max_depth" value="16"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world">
            <lookat origin="0.6, 0.6, 3.2" target="3.2, -1.9, 0" up="0, 1, 0"/>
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

    <!-- A dim lamp above, so that the screen shows (the room is otherwise dark). -->
    <shape type="rectangle">
        <transform name="to_world">
            <scale value="1.5"/>
            <lookat origin="1.5, 4, 1.5" target="2.5, 0, 0" up="0, 0, 1"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="$lamp"/>
        </emitter>
    </shape>

    <!-- The slit: 0.04 wide (in the dispersion plane) x 0.8 long, emitting along its
         normal d_in = (0.837, 0.547, 0), centred 2 units before the entry point
         (-0.25, 0.144, 0) on the prism's left face. -->
    <shape type="rectangle">
        <transform name="to_world">
            <scale x="0.02" y="0.4"/>
            <lookat origin="-1.924, -0.950, 0" target="-1.087, -0.403, 0" up="0, 0, 1"/>
        </transform>
        <emitter type="directionalarea">
            <rgb name="radiance" value="$beam"/>
        </emitter>
    </shape>

    <!-- Equilateral prism, edge 1, length 1.6 (meshes/prism.ply). -->
    <shape type="ply" id="prism">
        <string name="filename" value="meshes/prism.ply"/>
        <boolean name="face_normals" value="true"/>
        <bsdf type="glass">
            <string name="eta" value="$eta"/>
            <string name="dispersion" value="$dispersion"/>
        </bsdf>
    </shape>

    <!-- The screen, 2 x 2, 4 units from the exit point (0.25, 0.144, 0) along the
         d-line exit direction (0.837, -0.547, 0), facing the prism. -->
    <shape type="rectangle" id="screen">
        <transform name="to_world">
            <lookat origin="3.598, -2.044, 0" target="2.761, -1.497, 0" up="0, 1, 0"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.8"/>
        </bsdf>
    </shape>
</scene>
