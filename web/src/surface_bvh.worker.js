// Builds the bounding-volume hierarchy of one tile mesh off the main thread. The geometry's own
// arrays are copies, and the hierarchy is "indirect" (triangles are not reordered), so the tile's
// index buffer, already on the GPU, stays valid.
import { BufferAttribute, BufferGeometry } from 'three';
import { MeshBVH } from 'three-mesh-bvh';

self.onmessage = ({ data: { id, position, index } }) => {
  try {
    const geometry = new BufferGeometry();
    geometry.setAttribute('position', new BufferAttribute(position, 3));
    if (index) geometry.setIndex(new BufferAttribute(index, 1));
    const { roots, indirectBuffer } = MeshBVH.serialize(new MeshBVH(geometry, { indirect: true }), { cloneBuffers: false });
    const buffers = [...roots, indirectBuffer].filter(Boolean).map((array) => array.buffer ?? array);
    self.postMessage({ id, roots, indirectBuffer }, buffers);
  } catch (error) {
    self.postMessage({ id, error: error.message });
  }
};
