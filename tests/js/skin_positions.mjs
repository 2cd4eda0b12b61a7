// three.js under Node: load a .glb with GLTFLoader, play one animation with AnimationMixer and
// write the world positions of every mesh's vertices at the given times, as three.js computes
// them for drawing (morph targets, then SkinnedMesh bone transforms: Mesh.getVertexPosition).
// Usage: node tests/js/skin_positions.mjs FILE.glb ANIMATION_INDEX OUT.bin TIME [TIME ...]
// OUT.bin: float64 little-endian; per time, the vertices of every mesh (traversal order), then
// the world position of every other named node (joints): times × (vertices + nodes) × 3.
// A JSON line on stdout names the meshes (with their vertex counts) and the nodes.
import fs from 'node:fs';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';

const [file, animationIndex, out, ...timeArgs] = process.argv.slice(2);
const bytes = fs.readFileSync(file);
const data = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(data, '', resolve, reject));
const scene = gltf.scene;
const meshes = [];
const nodes = [];
scene.traverse((object) => {
  if (object.isMesh) meshes.push(object);
  else if (object !== scene && object.name) nodes.push(object);
});
const mixer = new THREE.AnimationMixer(scene);
const index = Number(animationIndex);
if (index >= 0) {
  const action = mixer.clipAction(gltf.animations[index]);
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true; // the last key is held at the clip's end, not wrapped to 0
  action.play();
}
const values = [];
const vertex = new THREE.Vector3();
const action = index >= 0 ? mixer.existingAction(gltf.animations[index]) : null;
for (const time of timeArgs.map(Number)) {
  if (action) action.paused = false; // a clamped LoopOnce action pauses at its end
  mixer.setTime(time);
  scene.updateMatrixWorld(true);
  for (const mesh of meshes) {
    const count = mesh.geometry.attributes.position.count;
    for (let i = 0; i < count; i++) {
      mesh.getVertexPosition(i, vertex);
      vertex.applyMatrix4(mesh.matrixWorld);
      values.push(vertex.x, vertex.y, vertex.z);
    }
  }
  for (const node of nodes) {
    vertex.setFromMatrixPosition(node.matrixWorld);
    values.push(vertex.x, vertex.y, vertex.z);
  }
}
fs.writeFileSync(out, Buffer.from(new Float64Array(values).buffer));
process.stdout.write(JSON.stringify({
  meshes: meshes.map((m) => ({ name: m.name, vertices: m.geometry.attributes.position.count,
    skinned: Boolean(m.isSkinnedMesh) })),
  nodes: nodes.map((n) => n.name),
  animations: gltf.animations.map((a) => ({ name: a.name, duration: a.duration })),
}) + '\n');
