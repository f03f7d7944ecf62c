<!-- Refraction, after Pixar's "Geri's Game" (1997): a tumbler of water and a wine
     glass on a chess board. Glass is the project's `glass` BSDF (smooth dielectric,
     relative IOR eta = 1.5), the water a second closed surface with eta = 1.33
     (separated from the glass by a thin air gap; scenes/make_meshes.py). The
     default integrator `mirror` ray traces the refracted and reflected rays through
     every interface (Snell's law, Fresnel, total internal reflection); the
     environment-mapped alternative (integrator envmapping) refracts once at the
     first surface and looks the refracted direction up in the environment map, so
     the board seen through the glasses, the second interfaces and the water are
     missing. Lit by a photo studio (Poly Haven "studio", CC0).
         mirrorenv render scenes/refraction.xml -o refraction.png
     Parameters: res (width = height), spp, integrator, envmap, eta_glass, eta_water. -->
<scene version="3.0.0">
    <default name="spp" value="32"/>
    <default name="res" value="160"/>
    <default name="integrator" value="mirror"/>
    <default name="envmap" value="hdri/studio.exr"/>
    <default name="eta_glass" value="1.5"/>
    <default name="eta_water" value="1.33"/>

    <integrator type="$integrator"/>

    <sensor type="perspective">
        <float name="fov" value="36"/>
        <transform name="to_world">
            <lookat origin="0, 3.2, 8" target="0, 1.2, 0" up="0, 1, 0"/>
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
            <rotate y="1" angle="-60"/>
        </transform>
    </emitter>

    <shape type="ply" id="tumbler">
        <string name="filename" value="meshes/tumbler.ply"/>
        <transform name="to_world">
            <translate x="-1.1" y="0" z="0.3"/>
        </transform>
        <bsdf type="glass">
            <float name="eta" value="$eta_glass"/>
        </bsdf>
    </shape>

    <shape type="ply" id="water">
        <string name="filename" value="meshes/water.ply"/>
        <transform name="to_world">
            <translate x="-1.1" y="0" z="0.3"/>
        </transform>
        <bsdf type="glass">
            <float name="eta" value="$eta_water"/>
        </bsdf>
    </shape>

    <shape type="ply" id="wineglass">
        <string name="filename" value="meshes/wineglass.ply"/>
        <transform name="to_world">
            <translate x="1.2" y="0" z="-0.4"/>
        </transform>
        <bsdf type="glass">
            <float name="eta" value="$eta_glass"/>
        </bsdf>
    </shape>

    <shape type="rectangle" id="chess_board">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="4"/>
        </transform>
        <bsdf type="diffuse">
            <texture name="reflectance" type="checkerboard">
                <rgb name="color0" value="0.75, 0.65, 0.5"/>
                <rgb name="color1" value="0.12, 0.07, 0.04"/>
                <transform name="to_uv">
                    <scale value="4"/>
                </transform>
            </texture>
        </bsdf>
    </shape>
</scene>
