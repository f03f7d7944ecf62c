// common.glsl: what every mirrorenv shader shares (prepended to each stage after
// its #version line). All radiance is linear; all vectors are in world space.
//
// mirrorenv.raster #defines three constants before this file, one program per
// combination, so that the shader compiler removes the code a draw cannot need
// (a branch on a uniform still costs its arithmetic on a CPU rasterizer):
//   ENV_FORM     0: the environment is a cube map, 1: a sphere map;
//   MATERIAL     0: "local" (mirror, coated, Blinn-Phong), 1: "glass";
//   LIGHT_COUNT  the scene's point and directional lights (0 to MAX_LIGHTS).
//
// The environment E(d): the radiance arriving along a ray that travels in the
// world direction d and escapes to infinity (the environment-mapping assumption:
// the map holds only the distant surroundings, seen from everywhere at once).

uniform samplerCube env_cube;    // faces +x -x +y -y +z -z, OpenGL's table 8.19
uniform sampler2D env_sphere;    // the mirror ball as the disk inscribed in [0,1]^2
uniform int sphere_blender;      // sphere map orientation: 0 opengl, 1 blender
uniform mat3 env_to_local;       // world -> emitter-local frame (the inverse of to_world)
uniform float env_scale;         // the emitter's scale

vec3 environment(vec3 d_world)
{
    vec3 d_local = env_to_local * d_world;
    if (ENV_FORM == 0) {
        // Mitsuba's world is right-handed, OpenGL's cube frame left-handed seen from
        // inside: the same mirror as the cubemap emitter (and three.js).
        vec3 d_cube = vec3(-d_local.x, d_local.y, d_local.z);
        return env_scale * texture(env_cube, d_cube).rgb;
    }
    // GL_SPHERE_MAP: m = 2 sqrt(rx^2 + ry^2 + (rz + 1)^2), (s, t) = r.xy / m + 1/2.
    vec3 r = normalize(sphere_blender == 1 ? vec3(d_local.x, d_local.z, -d_local.y) : d_local);
    float m = 2.0 * sqrt(r.x * r.x + r.y * r.y + (r.z + 1.0) * (r.z + 1.0));
    vec2 st = r.xy / max(m, 1e-6) + 0.5;
    return env_scale * texture(env_sphere, st).rgb;
}

// ----------------------------------------------------------------------------
// Fresnel reflectance of a smooth dielectric: the formula of Mitsuba's
// mi.fresnel (and mirrorenv.optics.fresnel), literally. cos_i = -dot(d, n) is
// positive on the side n points to; eta = eta_t / eta_i seen from that side.
// Returns F (1 under total internal reflection) and, in eta_ti, the relative
// index along the direction of travel (the ratio GLSL's refract() takes).
// ----------------------------------------------------------------------------
float fresnel(float cos_i, float eta, out float eta_ti)
{
    bool outside = cos_i >= 0.0;
    float eta_it = outside ? eta : 1.0 / eta;
    eta_ti = outside ? 1.0 / eta : eta;
    float cos_t_sqr = 1.0 - eta_ti * eta_ti * (1.0 - cos_i * cos_i);
    float ci = abs(cos_i);
    float ct = sqrt(max(cos_t_sqr, 0.0));
    if (eta == 1.0) return 0.0;
    if (ci == 0.0) return 1.0;
    float a_s = (eta_it * ct - ci) / (eta_it * ct + ci);   // s-polarized amplitude
    float a_p = (eta_it * ci - ct) / (eta_it * ci + ct);   // p-polarized amplitude
    return 0.5 * (a_s * a_s + a_p * a_p);
}

// ----------------------------------------------------------------------------
// Materials, read from the Mitsuba scene's BSDFs (mirrorenv.raster.scene):
//   material 0 ("local"):  R(cos) E(r) + Blinn-Phong with the scene's lights
//                          + kd/pi * irradiance(n) from the environment;
//                          a conductor is this with kd = ks = 0;
//   material 1 ("glass"):  F ks E(r) + (1 - F) kt E(t), the envmapping integrator,
//                          per colour channel (F, t from that channel's index).
// R(cos) is the BSDF's own delta-reflection weight, tabulated over cos in [-1, 1]
// (the conductor's or the plastic coating's Fresnel term as Mitsuba evaluates it;
// 0 on the back of one-sided BSDFs).
// ----------------------------------------------------------------------------
uniform sampler2D reflectance_table;  // R(cos) at u = (cos + 1) / 2, one row
uniform vec3 kd_front;                // diffuse albedo, front / back side
uniform vec3 kd_back;
uniform int has_albedo_map;           // 1: the front albedo is a texture over uv
uniform sampler2D albedo_map;
uniform vec3 ks;                      // Blinn-Phong: specular colour and exponent
uniform float shininess;
uniform vec3 emission;                // an area light's radiance (front side)
uniform vec3 eta;                     // glass: relative index per colour channel
uniform vec3 ks_glass;                // glass: specular reflectance / transmittance tints
uniform vec3 kt_glass;

#define MAX_LIGHTS 8
uniform vec4 light_position[MAX_LIGHTS];   // w = 1: point light at xyz; w = 0: towards xyz
uniform vec3 light_power[MAX_LIGHTS];      // point: intensity (W/sr); directional: irradiance
uniform vec3 irradiance_sh[9];             // the environment's irradiance, 9 SH coefficients

// Irradiance E(n) at normal n from 9 spherical-harmonic coefficients of the
// environment's radiance, already convolved with the clamped cosine
// (Ramamoorthi and Hanrahan 2001, eq. 13; the coefficients are pre-multiplied).
vec3 irradiance(vec3 n)
{
    return irradiance_sh[0]
         + irradiance_sh[1] * n.y + irradiance_sh[2] * n.z + irradiance_sh[3] * n.x
         + irradiance_sh[4] * (n.x * n.y) + irradiance_sh[5] * (n.y * n.z)
         + irradiance_sh[6] * (3.0 * n.z * n.z - 1.0)
         + irradiance_sh[7] * (n.x * n.z) + irradiance_sh[8] * (n.x * n.x - n.y * n.y);
}

// Radiance leaving surface point p (normal n, unit; texture coordinates uv)
// towards the eye, seen along the unit direction d (eye -> p).
vec3 shade(vec3 p, vec3 n, vec3 d, vec2 uv)
{
    float cos_i = -dot(d, n);
    vec3 r = reflect(d, n);                      // r = d - 2 (n . d) n
    if (MATERIAL == 1) {
        // Chromatic dispersion (Fernando and Kilgard, The Cg Tutorial, 2003, ch. 7):
        // channel c refracts by its own index eta[c], with its own Fresnel term;
        // one refracted lookup per channel (one in all when the indices are equal).
        vec3 n_i = cos_i >= 0.0 ? n : -n;         // the normal on the incident side
        vec3 F, E_t, E = vec3(0.0);
        for (int c = 0; c < 3; ++c) {
            float eta_ti;
            F[c] = fresnel(cos_i, eta[c], eta_ti);
            if (c == 0 || eta[c] != eta[c - 1]) {
                vec3 t = refract(d, n_i, eta_ti); // (0, 0, 0) under total internal reflection
                E = F[c] < 1.0 ? environment(normalize(t)) : vec3(0.0);
            }
            E_t[c] = E[c];
        }
        return F * ks_glass * environment(r) + (1.0 - F) * kt_glass * E_t;
    }
    vec3 R = texture(reflectance_table, vec2(0.5 * (clamp(cos_i, -1.0, 1.0) + 1.0), 0.5)).rgb;
    vec3 L = R * environment(r);
    bool front = cos_i > 0.0;
    vec3 kd = !front ? kd_back : has_albedo_map == 1 ? texture(albedo_map, uv).rgb : kd_front;
    vec3 n_v = front ? n : -n;                    // the normal on the viewer's side
    vec3 wo = -d;
    L += kd / 3.14159265 * irradiance(n_v);
    for (int k = 0; k < LIGHT_COUNT; ++k) {
        vec3 wl = light_position[k].xyz;
        vec3 E = light_power[k];
        if (light_position[k].w > 0.5) {
            wl -= p;
            float dist2 = dot(wl, wl);
            wl *= inversesqrt(dist2);
            E /= dist2;                           // intensity / distance^2
        }
        float cos_l = dot(n_v, wl);
        if (cos_l <= 0.0) continue;
        vec3 h = normalize(wl + wo);
        // Normalized Blinn-Phong: kd/pi + ks (s + 8) / (8 pi) cos^s(theta_h).
        vec3 f = kd / 3.14159265
               + ks * (shininess + 8.0) / (8.0 * 3.14159265) * pow(max(dot(n_v, h), 0.0), shininess);
        L += f * E * cos_l;
    }
    if (front) L += emission;
    return L;
}
