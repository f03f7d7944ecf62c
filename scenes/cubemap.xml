<!-- Green (1986), "Environment mapping and other applications of world
     projections": mirror objects in a cube-mapped environment. The environment is
     a real HDRI (Poly Haven "courtyard", CC0) converted from lat-long to a cube map
     of six 96 x 96 faces in the horizontal-cross layout (scenes/envmaps/, made
     with mirrorenv convert by scenes/make_envmaps.py) and shown by the project's
     `cubemap` emitter. Three mirror spheres and a mirror teapot: the default
     integrator `mirror` shows them in each other (interreflections), the
     environment-mapped render (integrator envmapping) shows each reflecting the
     cube map only.
         mirrorenv render scenes/cubemap.xml -o cubemap.png
     Parameters: res (width = height), spp, integrator, cubemap (file). -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="res" value="160"/>
    <default name="integrator" value="mirror"/>
    <default name="cubemap" value="envmaps/courtyard_cross.exr"/>

    <integrator type="$integrator"/>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0, 2.5, 7.5" target="0, 0.9, 0" up="0, 1, 0"/>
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

    <emitter type="cubemap" id="env">
        <string name="filename" value="$cubemap"/>
    </emitter>

    <shape type="sphere" id="big_sphere">
        <point name="center" x="-1.3" y="1.1" z="-0.6"/>
        <float name="radius" value="1.1"/>
        <bsdf type="conductor">
            <string name="material" value="none"/>
        </bsdf>
    </shape>

    <shape type="sphere" id="small_sphere">
        <point name="center" x="0.3" y="0.45" z="1.3"/>
        <float name="radius" value="0.45"/>
        <bsdf type="conductor">
            <string name="material" value="none"/>
        </bsdf>
    </shape>

    <shape type="sphere" id="gold_sphere">
        <point name="center" x="1.9" y="0.7" z="0.4"/>
        <float name="radius" value="0.7"/>
        <bsdf type="conductor">
            <string name="material" value="none"/>
            <rgb name="specular_reflectance" value="1.0, 0.78, 0.34"/>
        </bsdf>
    </shape>

    <shape type="ply" id="teapot">
        <string name="filename" value="meshes/teapot.ply"/>
        <transform name="to_world">
            <scale value="0.38"/>
            <rotate y="1" angle="-30"/>
            <translate x="0.6" y="1.0" z="-1.4"/>
        </transform>
        <bsdf type="conductor">
            <string name="material" value="none"/>
        </bsdf>
    </shape>
</scene>
