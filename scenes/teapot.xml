<!-- The flagship: Blinn and Newell (1976), "Texture and reflection in computer
     generated images", set up as the lecture's first sketch (a mirror over a
     checkerboard ground with nearby objects). The Utah teapot, tessellated from
     Newell's 32 Bezier patches by mirrorenv.geometry.teapot (meshes/teapot.ply, made
     by scenes/make_meshes.py), stands on a checkerboard table beside a cup
     (meshes/tumbler.ply, glazed blue) and a yellow ball, in a lat-long environment of
     a room with windows (Poly Haven "interior", CC0). The teapot is stock smooth
     `plastic`: a diffuse base under a perfectly specular coating whose reflectance
     follows Fresnel's law.

     Ray tracing (the default integrator `mirror`) follows the coating's mirror rays,
     so the body reflects the cup, the ball, the checkerboard and its own spout and
     lid. Environment mapping (`envmapping`) looks every reflected direction up in the
     room's map, as if everything were infinitely far away: the neighbours are missing
     from the teapot, which shows the room only. scenes/README.md has the commands and
     the difference image.
         mirrorenv render teapot -o teapot.png
         mirrorenv render teapot -o teapot_em.png -D integrator=envmapping
         (and `mirrorenv compare teapot` with a = mirror, b = envmapping)
     Parameters: res (image width; the height follows at 4:3 unless `height` is given),
     height, spp, integrator, envmap, ior (index of refraction of the coating: its
     reflectance is 25 % at normal incidence for 3.0, 4 % for 1.5). -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="res" value="200"/>
    <default name="height" value="150"/>
    <default name="integrator" value="mirror"/>
    <default name="envmap" value="hdri/interior.exr"/>
    <default name="tint" value="0.95, 0.64, 0.45"/>

    <integrator type="$integrator"/>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="4.5, 4.6, 11.0" target="0.0, 1.2, 0.6" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$height"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <emitter type="envmap" id="env">
        <string name="filename" value="$envmap"/>
        <transform name="to_world">
            <rotate y="1" angle="30"/>
        </transform>
    </emitter>

    <shape type="ply" id="teapot">
        <string name="filename" value="meshes/teapot.ply"/>
        <!-- A polished copper-coloured metal: a perfect mirror scaled by a tint, so that
             the reflections are what one sees. -->
        <bsdf type="conductor">
            <string name="material" value="none"/>
            <rgb name="specular_reflectance" value="$tint"/>
        </bsdf>
    </shape>

    <!-- The neighbours: what ray tracing shows in the teapot and environment mapping
         cannot. -->
    <shape type="ply" id="cup">
        <string name="filename" value="meshes/tumbler.ply"/>
        <transform name="to_world">
            <scale value="0.62"/>
            <translate x="-2.3" y="0" z="2.4"/>
        </transform>
        <bsdf type="plastic">
            <rgb name="diffuse_reflectance" value="0.05, 0.15, 0.6"/>
        </bsdf>
    </shape>

    <shape type="sphere" id="ball">
        <point name="center" x="1.9" y="0.75" z="2.6"/>
        <float name="radius" value="0.75"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.75, 0.6, 0.05"/>
        </bsdf>
    </shape>

    <shape type="rectangle" id="table">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="9"/>
        </transform>
        <bsdf type="diffuse">
            <texture name="reflectance" type="checkerboard">
                <rgb name="color0" value="0.75"/>
                <rgb name="color1" value="0.06"/>
                <transform name="to_uv">
                    <scale value="6"/>
                </transform>
            </texture>
        </bsdf>
    </shape>
</scene>
