<!-- The foundation demo: a mirror sphere and a diffuse sphere over a checkerboard,
     lit by a real HDRI (Poly Haven "courtyard", CC0). Stock plugins only.
     mirrorenv render scenes/demo.xml -o demo.png -->
<scene version="3.0.0">
    <default name="spp" value="32"/>
    <default name="res" value="320"/>
    <default name="envmap" value="hdri/courtyard.exr"/>

    <integrator type="path">
        <integer name="max_depth" value="8"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0, 1.6, 6" target="0, 0.6, 0" up="0, 1, 0"/>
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

    <shape type="sphere">
        <point name="center" x="-0.75" y="0.7" z="0"/>
        <float name="radius" value="0.7"/>
        <bsdf type="conductor">
            <string name="material" value="none"/>
        </bsdf>
    </shape>

    <shape type="sphere">
        <point name="center" x="0.9" y="0.5" z="0.6"/>
        <float name="radius" value="0.5"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.7, 0.25, 0.2"/>
        </bsdf>
    </shape>

    <shape type="rectangle">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="4"/>
        </transform>
        <bsdf type="diffuse">
            <texture name="reflectance" type="checkerboard">
                <rgb name="color0" value="0.85"/>
                <rgb name="color1" value="0.1"/>
                <transform name="to_uv">
                    <scale value="8"/>
                </transform>
            </texture>
        </bsdf>
    </shape>
</scene>
