// warpskin view: plays the glTF the server names in /info.json with the vendored three.js.
// Play/Pause (Space), a frame scrubber, wireframe and joints toggles, an orbit camera.
// window.warpskinViewer exposes the state for tests (headless Chromium) and the console.
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const $ = (id) => document.getElementById(id);
const view = $('view');
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x20242a);
scene.add(new THREE.HemisphereLight(0xffffff, 0x404048, 2.0));
const sun = new THREE.DirectionalLight(0xffffff, 2.0);
sun.position.set(1, 2, 1.5);
scene.add(sun);
const camera = new THREE.PerspectiveCamera(40, 1, 0.01, 1000);
const controls = new OrbitControls(camera, renderer.domElement);

const state = {
  ready: false, playing: false, time: 0, fps: 24, frames: 1, duration: 0,
  mixer: null, action: null, clips: [], joints: null,
};

function resize() {
  const width = view.clientWidth || 1;
  const height = view.clientHeight || 1;
  renderer.setSize(width, height, false);
  renderer.domElement.style.width = `${width}px`;
  renderer.domElement.style.height = `${height}px`;
  camera.aspect = width / height;
  camera.updateProjectionMatrix();
}

// key rate of a clip: one over the smallest key interval (warpskin writes one key per frame)
function clipRate(clip) {
  let step = Infinity;
  for (const track of clip.tracks) {
    for (let k = 1; k < track.times.length; k++) step = Math.min(step, track.times[k] - track.times[k - 1]);
  }
  return Number.isFinite(step) && step > 0 ? Math.round(1000 / step) / 1000 : 24;
}

function useClip(index) {
  if (state.action) state.action.stop();
  const clip = state.clips[index];
  state.action = null;
  state.duration = 0;
  state.frames = 1;
  if (clip) {
    state.action = state.mixer.clipAction(clip);
    state.action.setLoop(THREE.LoopOnce, 1);
    state.action.clampWhenFinished = true; // the end shows the last key, not the first
    state.action.play();
    state.fps = clipRate(clip);
    state.duration = clip.duration;
    state.frames = Math.round(clip.duration * state.fps) + 1;
  }
  $('time').max = String(state.frames - 1);
  $('fps').value = `${state.fps} fps`;
  setTime(0);
}

function frameOf(time) {
  return Math.min(state.frames - 1, Math.floor(time * state.fps + 1e-6));
}

function setTime(time) {
  state.time = time;
  if (state.action) {
    state.action.enabled = true;
    state.action.paused = false; // a clamped LoopOnce action pauses at its end
    state.mixer.setTime(Math.min(time, state.duration));
  }
  const frame = frameOf(time);
  $('time').value = String(frame);
  $('frame').value = `frame ${frame} / ${state.frames - 1}`;
  scene.updateMatrixWorld(true);
  updateJoints();
}

function setFrame(frame) {
  setTime(Math.max(0, Math.min(state.frames - 1, frame)) / state.fps);
}

function setPlaying(playing) {
  state.playing = playing && state.frames > 1;
  $('play').textContent = state.playing ? 'Pause' : 'Play';
}

// joints: lines from each joint to its parent joint, points at the joints
function makeJoints(root) {
  const joints = new Set();
  root.traverse((object) => {
    if (object.isSkinnedMesh) object.skeleton.bones.forEach((bone) => joints.add(bone));
  });
  if (joints.size === 0) { // no skin (motion only): every node that is not a mesh
    root.traverse((object) => { if (object !== root && !object.isMesh) joints.add(object); });
  }
  const list = [...joints];
  const pairs = list.filter((j) => joints.has(j.parent));
  const lines = new THREE.BufferGeometry();
  lines.setAttribute('position', new THREE.Float32BufferAttribute(new Float32Array(pairs.length * 6), 3));
  const points = new THREE.BufferGeometry();
  points.setAttribute('position', new THREE.Float32BufferAttribute(new Float32Array(list.length * 3), 3));
  const overlay = { depthTest: false, transparent: true };
  const group = new THREE.Group();
  group.add(new THREE.LineSegments(lines, new THREE.LineBasicMaterial({ color: 0xffb000, ...overlay })));
  group.add(new THREE.Points(points, new THREE.PointsMaterial({ color: 0xff5030, size: 6, sizeAttenuation: false, ...overlay })));
  group.renderOrder = 1;
  group.visible = $('joints').checked;
  scene.add(group);
  return { group, list, pairs, lines, points };
}

function updateJoints() {
  const joints = state.joints;
  if (!joints || !joints.group.visible) return;
  const p = new THREE.Vector3();
  const line = joints.lines.attributes.position;
  joints.pairs.forEach((joint, k) => {
    p.setFromMatrixPosition(joint.parent.matrixWorld);
    line.setXYZ(2 * k, p.x, p.y, p.z);
    p.setFromMatrixPosition(joint.matrixWorld);
    line.setXYZ(2 * k + 1, p.x, p.y, p.z);
  });
  line.needsUpdate = true;
  const point = joints.points.attributes.position;
  joints.list.forEach((joint, k) => {
    p.setFromMatrixPosition(joint.matrixWorld);
    point.setXYZ(k, p.x, p.y, p.z);
  });
  point.needsUpdate = true;
  joints.lines.computeBoundingSphere();
  joints.points.computeBoundingSphere();
}

function frameCamera(root) {
  const box = new THREE.Box3().setFromObject(root, true);
  if (box.isEmpty() && state.joints) {
    state.joints.list.forEach((j) => box.expandByPoint(new THREE.Vector3().setFromMatrixPosition(j.matrixWorld)));
  }
  if (box.isEmpty()) box.set(new THREE.Vector3(-1, -1, -1), new THREE.Vector3(1, 1, 1));
  const center = box.getCenter(new THREE.Vector3());
  const size = Math.max(box.getSize(new THREE.Vector3()).length(), 1e-3);
  camera.near = size / 1000;
  camera.far = size * 100;
  camera.position.copy(center).add(new THREE.Vector3(0.6, 0.35, 1.0).normalize().multiplyScalar(size * 1.7));
  camera.updateProjectionMatrix();
  controls.target.copy(center);
  controls.update();
}

async function start() {
  const info = await (await fetch('/info.json')).json();
  $('title').textContent = info.name;
  document.title = `warpskin view: ${info.name}`;
  const gltf = await new GLTFLoader().loadAsync(info.asset);
  const root = gltf.scene;
  scene.add(root);
  state.mixer = new THREE.AnimationMixer(root);
  state.clips = gltf.animations;
  const select = $('clip');
  state.clips.forEach((clip, k) => select.add(new Option(clip.name || `animation ${k}`, String(k))));
  select.hidden = state.clips.length < 2;
  root.updateMatrixWorld(true);
  state.joints = makeJoints(root);
  useClip(0);
  frameCamera(root);
  resize();
  state.ready = true;
  document.body.dataset.ready = '1';
}

$('play').addEventListener('click', () => { setPlaying(!state.playing); $('play').blur(); });
$('time').addEventListener('input', () => setFrame(Number($('time').value)));
$('clip').addEventListener('change', () => useClip(Number($('clip').value)));
$('wireframe').addEventListener('change', () => {
  scene.traverse((object) => {
    if (object.isMesh) [].concat(object.material).forEach((m) => { m.wireframe = $('wireframe').checked; });
  });
});
$('joints').addEventListener('change', () => {
  if (state.joints) state.joints.group.visible = $('joints').checked;
  updateJoints();
});
window.addEventListener('keydown', (event) => {
  if (event.code !== 'Space' || event.target.tagName === 'SELECT') return;
  event.preventDefault();
  if (!event.repeat) setPlaying(!state.playing);
});
window.addEventListener('keyup', (event) => { if (event.code === 'Space') event.preventDefault(); });
window.addEventListener('resize', resize);

const timer = new THREE.Timer();
renderer.setAnimationLoop((timestamp) => {
  timer.update(timestamp);
  const dt = Math.min(timer.getDelta(), 0.25); // a stalled tab resumes, it does not jump
  if (state.ready && state.playing) {
    const length = state.frames / state.fps; // the last frame shows for 1/fps, then frame 0
    setTime((state.time + dt) % length);
  }
  controls.update();
  renderer.render(scene, camera);
});

window.warpskinViewer = {
  get ready() { return state.ready; },
  get playing() { return state.playing; },
  get frame() { return frameOf(state.time); },
  get frames() { return state.frames; },
  get fps() { return state.fps; },
  setFrame, setPlaying,
};

start().catch((error) => {
  $('message').textContent = `cannot show this file: ${error.message || error}`;
  console.error('warpskin view:', error);
});
