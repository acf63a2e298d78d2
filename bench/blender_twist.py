# Times Blender's SimpleDeform twist re-evaluation (the modifier's angle changes, the depsgraph
# re-evaluates the mesh), for a side-by-side comparison with bench_twist:
#   blender -b --factory-startup --python bench/blender_twist.py -- MESH.off
import statistics
import sys
import time

import bpy


def read_off(path):
    with open(path) as f:
        toks = f.read().split()
    nv, nf = int(toks[1]), int(toks[2])
    i = 4
    verts = [(float(toks[i + 3 * k]), float(toks[i + 3 * k + 1]), float(toks[i + 3 * k + 2]))
             for k in range(nv)]
    i += 3 * nv
    faces = []
    for _ in range(nf):
        n = int(toks[i])
        faces.append(tuple(int(t) for t in toks[i + 1:i + 1 + n]))
        i += 1 + n
    return verts, faces


path = sys.argv[sys.argv.index("--") + 1]
verts, faces = read_off(path)
mesh = bpy.data.meshes.new("pillar")
mesh.from_pydata(verts, [], faces)
obj = bpy.data.objects.new("pillar", mesh)
bpy.context.scene.collection.objects.link(obj)
mod = obj.modifiers.new("twist", "SIMPLE_DEFORM")
mod.deform_method = "TWIST"
mod.deform_axis = "Z"
mod.angle = 1.5707963
layer = bpy.context.view_layer
layer.update()
times = []
for k in range(31):
    mod.angle = 0.5 + 0.01 * k
    start = time.perf_counter()
    layer.update()
    times.append((time.perf_counter() - start) * 1e3)
ms = statistics.median(times)
print("blender %s SimpleDeform twist re-evaluation: V=%d  %.1f ms (%.1f ns/v), threads=%d"
      % (bpy.app.version_string, len(verts), ms, ms * 1e6 / len(verts),
         bpy.context.scene.render.threads))
