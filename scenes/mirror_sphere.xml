<!-- The lecture's first sketch: a mirror sphere over a checkerboard ground, ray
     traced (Whitted 1980). Camera rays that hit the sphere follow the mirror
     direction r = d - 2 (n . d) n and show the checkerboard (and the sphere's own
     shadow on it) and the sky; the checkerboard is shaded with direct light from a
     sun-lit sky (Poly Haven "sunrise", CC0) and a small spherical lamp.
         mirrorenv render scenes/mirror_sphere.xml -o mirror_sphere.png
     Parameters: res (width = height), spp, integrator (default mirror; try path or
     envmapping), envmap. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="res" value="160"/>
    <default name="integrator" value="mirror"/>
    <default name="envmap" value="hdri/sunrise.exr"/>

    <integrator type="$integrator"/>

    <sensor type="perspective">
        <float name="fov" value="38"/>
        <transform name="to_world">
            <lookat origin="0, 2.2, 6.5" target="0, 0.8, 0" up="0, 1, 0"/>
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
    </emitter>

    <shape type="sphere" id="lamp">
        <point name="center" x="-3" y="5" z="3"/>
        <float name="radius" value="0.4"/>
        <emitter type="area">
            <rgb name="radiance" value="40"/>
        </emitter>
    </shape>

    <shape type="sphere" id="mirror_sphere">
        <point name="center" x="0" y="1" z="0"/>
        <float name="radius" value="1"/>
        <bsdf type="conductor">
            <string name="material" value="none"/>
        </bsdf>
    </shape>

    <shape type="rectangle" id="checkerboard">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="5"/>
        </transform>
        <bsdf type="diffuse">
            <texture name="reflectance" type="checkerboard">
                <rgb name="color0" value="0.8"/>
                <rgb name="color1" value="0.08"/>
                <transform name="to_uv">
                    <scale value="10"/>
                </transform>
            </texture>
        </bsdf>
    </shape>
</scene>
