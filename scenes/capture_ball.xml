<!-- Capture, step 1: the "photograph" of a mirror ball. An orthographic camera on
     +Z looks at a perfect mirror sphere of radius 1 at the origin, which stands in a
     lat-long environment (Poly Haven "city", CC0). The ball fills the central 80 %
     of the square image; every pixel on it shows the environment in the reflected
     direction r = 2 (n . v) n - v, v = +Z: the image is an OpenGL sphere map
     (centre: +Z, rim: -Z). scenes/make_envmaps.py renders it at 320 x 320 and cuts
     the ball out with mirrorenv capture (centre 160,160, radius 128 pixels) into
     scenes/envmaps/city_sphere.exr; scenes/capture_relight.xml lights a teapot with
     the result.
         mirrorenv render scenes/capture_ball.xml -o ball.exr -D res=320 -D spp=64
         mirrorenv capture ball.exr -o city_sphere.exr (options in make_envmaps.py)
     Parameters: res (width = height), spp, integrator, envmap. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="res" value="160"/>
    <default name="integrator" value="path"/>
    <default name="envmap" value="hdri/city.exr"/>

    <integrator type="$integrator"/>

    <sensor type="orthographic">
        <transform name="to_world">
            <!-- The orthographic window is [-1, 1]^2 in the sensor frame, scaled to
                 [-1.25, 1.25]^2: the unit ball spans 80 % of the image. -->
            <scale x="1.25" y="1.25"/>
            <lookat origin="0, 0, 10" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <emitter type="envmap" id="env">
        <string name="filename" value="$envmap"/>
    </emitter>

    <shape type="sphere" id="mirror_ball">
        <point name="center" x="0" y="0" z="0"/>
        <float name="radius" value="1"/>
        <bsdf type="conductor">
            <string name="material" value="none"/>
        </bsdf>
    </shape>
</scene>
