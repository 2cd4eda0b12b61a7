// The reference implementation's cost per update: N chains of J joints, two colliders each.
//
//   node tools/js/springbone_bench.mjs CHAINS JOINTS FRAMES
//
// Builds the same rig as tools/bench_dynamics.py in three.js (a root; per chain a base node
// and J joints of 0.05 m, a sphere and a capsule collider on the base), registers every joint
// with a VRMSpringBoneManager, moves the root each frame and times manager.update(1 / 60).
// Prints one JSON line: {"chains", "joints", "frames", "ms_per_update": median}.
import * as THREE from "three";
import {
  VRMSpringBoneCollider, VRMSpringBoneColliderShapeCapsule, VRMSpringBoneColliderShapeSphere,
  VRMSpringBoneJoint, VRMSpringBoneManager,
} from "@pixiv/three-vrm-springbone";

const [chains, joints, frames] = process.argv.slice(2).map(Number);
const root = new THREE.Object3D();
const manager = new VRMSpringBoneManager();
for (let c = 0; c < chains; c++) {
  const base = new THREE.Object3D();
  base.position.set((c % 100) * 0.3, 1.0, Math.floor(c / 100) * 0.3);
  root.add(base);
  const sphere = new VRMSpringBoneCollider(new VRMSpringBoneColliderShapeSphere({
    offset: new THREE.Vector3(0, 0, 0.05), radius: 0.08 }));
  const capsule = new VRMSpringBoneCollider(new VRMSpringBoneColliderShapeCapsule({
    offset: new THREE.Vector3(0, -0.3, 0.05), tail: new THREE.Vector3(0, 0.1, 0.05),
    radius: 0.05 }));
  base.add(sphere, capsule);
  const group = { colliders: [sphere, capsule] };
  const nodes = [];
  let parent = base;
  for (let j = 0; j <= joints; j++) {
    const node = new THREE.Object3D();
    node.position.set(0, j === 0 ? 0 : -0.05, j === 0 ? -0.05 : 0);
    parent.add(node);
    nodes.push(node);
    parent = node;
  }
  for (let j = 0; j < joints; j++) {
    manager.addJoint(new VRMSpringBoneJoint(nodes[j], nodes[j + 1], {
      stiffness: 1.0, dragForce: 0.4, gravityPower: 0.5, hitRadius: 0.02 }, [group]));
  }
}
root.updateMatrixWorld(true);
manager.setInitState();
const times = [];
for (let f = 1; f <= frames; f++) {
  root.position.set(0.3 * Math.sin(f / 10), 0, 0.2 * Math.sin(f / 7));
  const start = process.hrtime.bigint();
  manager.update(1 / 60);
  times.push(Number(process.hrtime.bigint() - start) / 1e6);
  root.updateMatrixWorld();
}
times.sort((a, b) => a - b);
console.log(JSON.stringify({ chains, joints, frames, ms_per_update: times[times.length >> 1] }));
