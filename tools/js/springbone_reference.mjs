// Play a glTF's VRMC_springBone springs with the reference implementation, headless.
//
//   node tools/js/springbone_reference.mjs FILE.glb FPS FRAMES OUT.json
//
// Loads FILE.glb with three's GLTFLoader.parse (no browser) and @pixiv/three-vrm-springbone's
// VRMSpringBoneLoaderPlugin, plays the file's first animation with an AnimationMixer and, like
// an application's frame loop, per frame k >= 1: mixer at k / FPS, springBoneManager.update(1 / FPS),
// scene.updateMatrixWorld() (the render). Frame 0 is the rest state under the clip's first
// pose (setInitState after the mixer is at 0). Writes {"positions": [frame][node] = [x, y, z]}
// (world positions of every glTF node, by node index).
import { readFileSync, writeFileSync } from "node:fs";
import * as THREE from "three";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";
import { VRMSpringBoneLoaderPlugin } from "@pixiv/three-vrm-springbone";

const [file, fpsText, framesText, out] = process.argv.slice(2);
const fps = Number(fpsText);
const frames = Number(framesText);
const bytes = readFileSync(file);
const data = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);

const loader = new GLTFLoader();
loader.register((parser) => new VRMSpringBoneLoaderPlugin(parser));
const gltf = await loader.parseAsync(data, "");
const manager = gltf.userData.vrmSpringBoneManager;
if (!manager) throw new Error(`${file}: no VRMC_springBone springs were loaded`);
const nodes = await gltf.parser.getDependencies("node");
const scene = gltf.scene;

let mixer = null;
if (gltf.animations.length) {
  mixer = new THREE.AnimationMixer(scene);
  const action = mixer.clipAction(gltf.animations[0]);
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true;
  action.play();
  mixer.setTime(0);
}
scene.updateMatrixWorld(true);
manager.setInitState();

const positions = [];
const record = () => {
  positions.push(nodes.map((node) => {
    const p = new THREE.Vector3().setFromMatrixPosition(node.matrixWorld);
    return [p.x, p.y, p.z];
  }));
};
record();
const dt = 1 / fps;
for (let k = 1; k < frames; k++) {
  if (mixer) mixer.setTime(k / fps);
  manager.update(dt);
  scene.updateMatrixWorld();
  record();
}
writeFileSync(out, JSON.stringify({ positions }));
