<!-- The environment-at-infinity quiz. A square mirror and four objects:
       A red sphere     between the camera and the mirror, to the left;
       B green cube     behind the camera (never seen directly);
       C blue sphere    behind the mirror (hidden by it);
       D yellow cube    right of the mirror, in view but not in what it reflects;
     on a grey floor (the mirror has a dark frame), in a lat-long environment (Poly Haven "courtyard", CC0).
     Which objects does one see directly, and which in the mirror? Ray tracing
     (integrator mirror) follows the reflected rays into the scene: A, B and the
     floor appear in the mirror. Environment mapping (integrator envmapping) looks
     the reflected direction up in the environment map, which holds only the
     distant surroundings: no object appears in the mirror. Directly, both show A,
     D and the floor. notebooks/01_raytracing_vs_envmapping.ipynb answers the quiz
     from per-pixel shape ids of the renders.
         mirrorenv render scenes/quiz.xml -o quiz.png
         mirrorenv render scenes/quiz.xml -o quiz_em.png -D integrator=envmapping
     Parameters: res (width = height), spp, integrator, envmap. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="res" value="160"/>
    <default name="integrator" value="mirror"/>
    <default name="envmap" value="hdri/courtyard.exr"/>

    <integrator type="$integrator"/>

    <sensor type="perspective">
        <float name="fov" value="55"/>
        <transform name="to_world">
            <lookat origin="0, 1.3, 3" target="0, 1.1, -2" up="0, 1, 0"/>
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

    <!-- The mirror: 1.6 x 1.6, centred at (0, 1.2, -2), facing +z (the camera). -->
    <shape type="rectangle" id="mirror">
        <transform name="to_world">
            <scale value="0.8"/>
            <translate x="0" y="1.2" z="-2"/>
        </transform>
        <bsdf type="conductor">
            <string name="material" value="none"/>
        </bsdf>
    </shape>

    <!-- A dark frame just behind the mirror, so that its edge reads. -->
    <shape type="rectangle" id="mirror_frame">
        <transform name="to_world">
            <scale value="0.9"/>
            <translate x="0" y="1.2" z="-2.02"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.12, 0.07, 0.04"/>
        </bsdf>
    </shape>

    <shape type="sphere" id="A_red_sphere">
        <point name="center" x="-0.8" y="0.45" z="0.8"/>
        <float name="radius" value="0.45"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.8, 0.1, 0.08"/>
        </bsdf>
    </shape>

    <shape type="cube" id="B_green_cube">
        <transform name="to_world">
            <scale value="0.3"/>
            <rotate y="1" angle="30"/>
            <translate x="0.4" y="1.1" z="4.5"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.1, 0.7, 0.15"/>
        </bsdf>
    </shape>

    <shape type="sphere" id="C_blue_sphere">
        <point name="center" x="0" y="1.2" z="-2.8"/>
        <float name="radius" value="0.35"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.1, 0.2, 0.85"/>
        </bsdf>
    </shape>

    <shape type="cube" id="D_yellow_cube">
        <transform name="to_world">
            <scale value="0.35"/>
            <rotate y="1" angle="20"/>
            <translate x="1.4" y="0.35" z="-1.0"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.85, 0.7, 0.05"/>
        </bsdf>
    </shape>

    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="8"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.45"/>
        </bsdf>
    </shape>
</scene>
