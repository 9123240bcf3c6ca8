"""Turn an rk scene into the plain arrays the peer renderers take (world space, float64)."""

from __future__ import annotations

import numpy as np


def light_tuples(lights) -> list:
    """[(kind, vec3, rgb3)]: kind "point" with a position or "directional" with the travel direction."""
    from ..scene import PointLight
    out = []
    for light in lights:
        if isinstance(light, PointLight):
            out.append(("point", np.asarray(light.position, float), np.asarray(light.intensity, float)))
        else:
            out.append(("directional", np.asarray(light.direction, float), np.asarray(light.intensity, float)))
    return out


def material_dict(material) -> dict:
    return {"ka": material.ka, "kd": material.kd, "ks": material.ks, "shininess": material.shininess,
            "color": np.asarray(material.color, float), "specular_color": np.asarray(material.specular_color, float)}


def peer_inputs(obj, camera, lights, ambient) -> dict:
    """Keyword arguments for ``render_reference`` / ``GLRenderer.render`` for one SceneObject:
    vertices and unit normals in world space, the camera's matrices, lights, ambient, material."""
    m = obj.transform
    v = obj.mesh.vertices @ m[:3, :3].T + m[:3, 3]
    nm = np.linalg.inv(m[:3, :3]).T
    n = obj.mesh.normals @ nm.T
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    return {"vertices": v, "faces": obj.drawn_faces.astype(np.int64), "normals": n,
            "view": camera.view_matrix, "proj": camera.projection_matrix(),
            "lights": light_tuples(lights), "ambient": np.asarray(ambient, float),
            "material": material_dict(obj.material), "ortho": camera.orthographic}
