<!-- Capture, step 2: the sphere map captured from the rendered mirror-ball
     photograph of scenes/capture_ball.xml (scenes/envmaps/city_sphere.exr, made
     with mirrorenv capture by scenes/make_envmaps.py) lights new objects through the
     project's `spheremap` emitter: a diffuse teapot and a small mirror sphere that
     shows the captured environment again. The sphere map's rim (the directions
     behind the ball, -Z) is its least resolved part: it faces the camera here.
         mirrorenv render scenes/capture_relight.xml -o relight.png
     Parameters: res (width = height), spp, integrator (default path), spheremap. -->
<scene version="3.0.0">
    <default name="spp" value="32"/>
    <default name="res" value="160"/>
    <default name="integrator" value="path"/>
    <default name="spheremap" value="envmaps/city_sphere.exr"/>

    <integrator type="$integrator"/>

    <sensor type="perspective">
        <float name="fov" value="38"/>
        <transform name="to_world">
            <lookat origin="2.5, 4.0, 9.5" target="0.3, 1.3, 0" up="0, 1, 0"/>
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

    <emitter type="spheremap" id="env">
        <string name="filename" value="$spheremap"/>
    </emitter>

    <shape type="ply" id="teapot">
        <string name="filename" value="meshes/teapot.ply"/>
        <transform name="to_world">
            <translate x="-0.5" y="0" z="0"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.75"/>
        </bsdf>
    </shape>

    <shape type="sphere" id="mirror_sphere">
        <point name="center" x="2.6" y="0.7" z="1.6"/>
        <float name="radius" value="0.7"/>
        <bsdf type="conductor">
            <string name="material" value="none"/>
        </bsdf>
    </shape>

    <shape type="disk" id="ground">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="6"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.4"/>
        </bsdf>
    </shape>
</scene>
