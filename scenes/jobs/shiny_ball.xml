<!-- A small scene for batch jobs and datasets: a mirror ball and a diffuse box on a
     diffuse floor in a lat-long environment (Poly Haven "studio", CC0). The film uses
     the box pixel filter, so that renders are bit-identical whichever worker and how
     many threads render them.
         mirrorenv render scenes/jobs/shiny_ball.xml -o ball.png
         mirrorenv batch scenes/jobs/example.toml
     Parameters: res (width = height), spp, integrator (default mirror), envmap. -->
<scene version="3.0.0">
    <default name="spp" value="8"/>
    <default name="res" value="64"/>
    <default name="integrator" value="mirror"/>
    <default name="envmap" value="../../mirrorenv/data/hdri/studio.exr"/>

    <integrator type="$integrator"/>

    <sensor type="perspective" id="front">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0, 1.6, 4.5" target="0, 0.7, 0" up="0, 1, 0"/>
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

    <sensor type="perspective" id="top">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0.5, 5, 0.5" target="0, 0.5, 0" up="0, 1, 0"/>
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

    <shape type="sphere" id="ball">
        <point name="center" x="-0.45" y="0.6" z="0"/>
        <float name="radius" value="0.6"/>
        <bsdf type="conductor">
            <string name="material" value="none"/>
        </bsdf>
    </shape>

    <shape type="cube" id="box">
        <transform name="to_world">
            <scale value="0.3"/>
            <rotate y="1" angle="30"/>
            <translate x="0.7" y="0.3" z="0.2"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.7, 0.25, 0.1"/>
        </bsdf>
    </shape>

    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="3"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.5"/>
        </bsdf>
    </shape>
</scene>
