// The nemf viewer page: job results (/viewer?job=ID&job=ID2, side by side), their keyframes as ghost
// poses, a reconstruction's input as an overlay, foot contacts, and dropped BVH, JSON or glTF files.
//
// The API key comes from the URL fragment (#key=...) or the key field; it is kept in sessionStorage and
// sent as X-API-Key on every /v1 request. window.nemfViewer exposes the state for tests and scripts.
// boot.js imports this module only where the browser offers WebGL 2.
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import {
  UNIT_SCALE, clipFromBVH, clipFromDoc, footContacts, frameWorld, keyframePoses, poseWorld,
} from "./motion.js";

const COLOURS = [0x4f8ef7, 0xf5873a, 0x3ccf6e, 0xe2456b, 0xb06cf3, 0x2cc5b8];
const KEY_STORAGE = "nemf-api-key";
const FINAL = new Set(["succeeded", "failed", "cancelled"]);
const POLL_MS = 500;
const MARGIN = 0.6; // metres between panels

const $ = (id) => document.getElementById(id);
const ui = {
  stage: $("stage"), status: $("status"), play: $("play"), speed: $("speed"), timeline: $("timeline"),
  marks: $("marks"), frame: $("frame"), ghosts: $("ghosts"), overlay: $("overlay"), contacts: $("contacts"),
  legend: $("legend"), file: $("file"), key: $("api-key"),
};

// --- the API key and requests ------------------------------------------------------------------

function takeKeyFromFragment() {
  const params = new URLSearchParams(location.hash.slice(1));
  if (params.has("key")) {
    sessionStorage.setItem(KEY_STORAGE, params.get("key"));
    history.replaceState(null, "", location.pathname + location.search); // the key leaves the address bar
  }
}

function apiKey() {
  return sessionStorage.getItem(KEY_STORAGE) || "";
}

class ApiError extends Error {
  constructor(status, message) {
    super(message);
    this.status = status;
  }
}

async function api(path) {
  const key = apiKey();
  const response = await fetch(new URL(`../v1/${path}`, location.href), {
    headers: key ? { "X-API-Key": key } : {},
    cache: "no-store",
  });
  if (!response.ok) {
    let detail = response.statusText;
    try { detail = (await response.json()).detail || detail; } catch { /* not JSON */ }
    if (response.status === 401) detail = "an API key is needed: enter it above (or open the page with #key=...)";
    throw new ApiError(response.status, `${path}: ${response.status} ${detail}`);
  }
  return response.json();
}

let modelSkeleton = null;
async function getModelSkeleton() {
  if (!modelSkeleton) modelSkeleton = (await api("model")).skeleton;
  return modelSkeleton;
}

const errors = [];
function status(text, isError = false) {
  ui.status.textContent = text;
  ui.status.classList.toggle("error", isError);
  if (isError) errors.push(text);
}

// --- the scene -----------------------------------------------------------------------------------

const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
ui.stage.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x14171c);
const camera = new THREE.PerspectiveCamera(45, 1, 0.01, 500);
camera.position.set(2.5, 1.8, 4);
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(0, 0.9, 0);
scene.add(new THREE.HemisphereLight(0xffffff, 0x303040, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.5);
sun.position.set(3, 6, 4);
scene.add(sun);
// The floor: a grid of short segments (software GL drops whole long lines that pass behind the camera).
function floorGrid(half = 15, step = 0.5) {
  const points = [], colours = [], minor = new THREE.Color(0x353b45), major = new THREE.Color(0x58606d);
  for (let i = -half; i <= half + 1e-9; i += step) {
    const colour = Math.abs(i - Math.round(i)) < 1e-9 ? major : minor;
    for (let s = -half; s < half - 1e-9; s += step) {
      points.push(i, 0, s, i, 0, s + step, s, 0, i, s + step, 0, i);
      for (let k = 0; k < 4; k++) colours.push(colour.r, colour.g, colour.b);
    }
  }
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.Float32BufferAttribute(points, 3));
  geometry.setAttribute("color", new THREE.Float32BufferAttribute(colours, 3));
  return new THREE.LineSegments(geometry, new THREE.LineBasicMaterial({ vertexColors: true }));
}
const grid = floorGrid();
scene.add(grid);
let dirty = true; // render only when something changed: software GL (a headless browser) is slow
const invalidate = () => { dirty = true; };
controls.addEventListener("change", invalidate);

function resize() {
  const { clientWidth: w, clientHeight: h } = ui.stage;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
  invalidate();
}
new ResizeObserver(resize).observe(ui.stage);

// Display coordinates: metres, Y up, from a clip's units and up axis.
function displayMatrix(clip) {
  const k = UNIT_SCALE[clip.units] ?? 1;
  if (clip.upAxis === "z") return [k, 0, 0, 0, 0, k, 0, -k, 0]; // (x, z, -y)
  if (clip.upAxis === "x") return [0, k, 0, k, 0, 0, 0, 0, -k]; // (y, x, -z)
  return [k, 0, 0, 0, k, 0, 0, 0, k];
}

function toDisplay(M, P, out) {
  for (let i = 0; i < P.length; i += 3) {
    const x = P[i], y = P[i + 1], z = P[i + 2];
    out[i] = M[0] * x + M[1] * y + M[2] * z;
    out[i + 1] = M[3] * x + M[4] * y + M[5] * z;
    out[i + 2] = M[6] * x + M[7] * y + M[8] * z;
  }
  return out;
}

const UP = new THREE.Vector3(0, 1, 0);
const sphere = new THREE.SphereGeometry(1, 14, 10);
const cylinder = new THREE.CylinderGeometry(1, 1, 1, 10);

// One drawn skeleton: bones as cylinders, joints as spheres (instanced), posed from world positions.
class Rig {
  constructor(clip, colour, opacity = 1) {
    this.clip = clip;
    this.M = displayMatrix(clip);
    const J = clip.names.length, E = clip.ends.length;
    this.segments = [];
    for (let j = 1; j < J; j++) if (clip.parents[j] >= 0) this.segments.push([clip.parents[j], j]);
    clip.ends.forEach((e, i) => this.segments.push([e.parent, J + i]));
    this.points = J;
    const material = new THREE.MeshStandardMaterial({
      color: colour, roughness: 0.6, transparent: opacity < 1, opacity, depthWrite: opacity >= 1,
    });
    this.bones = new THREE.InstancedMesh(cylinder, material, Math.max(this.segments.length, 1));
    this.joints = new THREE.InstancedMesh(sphere, material, J);
    this.group = new THREE.Group();
    this.group.add(this.bones, this.joints);
    this.display = new Float64Array((J + E) * 3);
    this.size = this.guessSize();
  }

  guessSize() { // about a bone's thickness: a fortieth of the rest pose's height, in metres
    let total = 0;
    for (let j = 1; j < this.clip.names.length; j++) {
      const o = this.clip.offsets;
      total += Math.hypot(o[3 * j], o[3 * j + 1], o[3 * j + 2]);
    }
    return Math.min(Math.max((total * (UNIT_SCALE[this.clip.units] ?? 1)) / 120, 0.006), 0.05);
  }

  pose(P) {
    const D = toDisplay(this.M, P, this.display);
    const m = new THREE.Matrix4(), q = new THREE.Quaternion(), a = new THREE.Vector3(), b = new THREE.Vector3();
    const r = this.size;
    this.segments.forEach(([i, j], s) => {
      a.set(D[3 * i], D[3 * i + 1], D[3 * i + 2]);
      b.set(D[3 * j], D[3 * j + 1], D[3 * j + 2]);
      const length = a.distanceTo(b);
      const dir = b.clone().sub(a);
      if (length > 1e-9) q.setFromUnitVectors(UP, dir.divideScalar(length)); else q.identity();
      m.compose(a.clone().add(b).multiplyScalar(0.5), q, new THREE.Vector3(r, Math.max(length, 1e-6), r));
      this.bones.setMatrixAt(s, m);
    });
    q.identity();
    for (let j = 0; j < this.points; j++) {
      m.compose(a.set(D[3 * j], D[3 * j + 1], D[3 * j + 2]), q, new THREE.Vector3(r * 1.7, r * 1.7, r * 1.7));
      this.joints.setMatrixAt(j, m);
    }
    this.bones.instanceMatrix.needsUpdate = true;
    this.joints.instanceMatrix.needsUpdate = true;
    this.bones.computeBoundingSphere();
    this.joints.computeBoundingSphere();
    return D;
  }
}

// --- panels --------------------------------------------------------------------------------------

const panels = [];

// A motion clip on the stage: the clip's rig, its keyframe ghosts, an input overlay, contact marks.
class ClipPanel {
  constructor(clip, { kind = "file", job = null, keyframes = null, input = null } = {}) {
    this.clip = clip;
    this.kind = kind;
    this.job = job;
    this.name = clip.name;
    this.frames = clip.frames;
    this.fps = clip.fps;
    this.colour = COLOURS[panels.length % COLOURS.length];
    this.group = new THREE.Group();
    this.rig = new Rig(clip, this.colour);
    this.group.add(this.rig.group);
    const stride = (clip.names.length + clip.ends.length) * 3;
    this.world = new Float64Array(clip.frames * stride); // every frame's positions, the clip's units
    for (let t = 0; t < clip.frames; t++) frameWorld(clip, t, this.world.subarray(t * stride, (t + 1) * stride));
    this.stride = stride;
    this.keyframes = [];
    this.ghostWorld = [];
    this.ghosts = new THREE.Group();
    if (keyframes) {
      const ghostColour = new THREE.Color(this.colour).lerp(new THREE.Color(0xffffff), 0.45);
      for (const key of keyframePoses(keyframes, clip)) {
        const ghost = new Rig(clip, ghostColour, 0.28);
        const world = poseWorld(clip, key.rot, key.root);
        ghost.pose(world);
        this.ghostWorld.push(world);
        this.ghosts.add(ghost.group);
        this.keyframes.push(key.frame);
      }
    }
    this.group.add(this.ghosts);
    this.overlay = null;
    if (input) {
      this.overlay = new Rig(input, 0xd0d4dc, 0.45);
      this.group.add(this.overlay.group);
    }
    this.contacts = footContacts(clip, this.world);
    this.contactMarks = this.contacts.joints.map(() => {
      const mark = new THREE.Mesh(
        new THREE.RingGeometry(0.04, 0.075, 32),
        new THREE.MeshBasicMaterial({ color: 0xffd23f, side: THREE.DoubleSide }),
      );
      mark.rotation.x = -Math.PI / 2;
      this.group.add(mark);
      return mark;
    });
    this.floor = this.lowest();
  }

  lowest() { // the display height of the floor: the lowest point of the motion
    const D = new Float64Array(this.stride);
    let low = Infinity;
    for (let t = 0; t < this.frames; t++) {
      toDisplay(this.rig.M, this.world.subarray(t * this.stride, (t + 1) * this.stride), D);
      for (let i = 1; i < D.length; i += 3) low = Math.min(low, D[i]);
    }
    return Number.isFinite(low) ? low : 0;
  }

  extent() { // display x and z range over all frames (before the panel's offset)
    const D = new Float64Array(this.stride), box = new THREE.Box3();
    for (let t = 0; t < this.frames; t++) {
      toDisplay(this.rig.M, this.world.subarray(t * this.stride, (t + 1) * this.stride), D);
      for (let i = 0; i < D.length; i += 3) box.expandByPoint(new THREE.Vector3(D[i], D[i + 1], D[i + 2]));
    }
    return box;
  }

  setFrame(f) {
    const t = Math.min(f, this.frames - 1);
    const D = this.rig.pose(this.world.subarray(t * this.stride, (t + 1) * this.stride));
    if (this.overlay) {
      const u = Math.min(f, this.overlay.clip.frames - 1);
      this.overlay.pose(frameWorld(this.overlay.clip, u));
      this.overlay.group.visible = ui.overlay.checked;
    }
    this.ghosts.visible = ui.ghosts.checked;
    const C = this.contacts.joints.length;
    this.contacts.joints.forEach((j, c) => {
      const mark = this.contactMarks[c];
      mark.visible = ui.contacts.checked && this.contacts.contact[t * C + c] === 1;
      mark.position.set(D[3 * j], this.floor + 0.002, D[3 * j + 2]);
    });
  }

  jointPositions(f) { // world positions (J, 3) of frame f, in the document's units and axes
    const t = Math.min(Math.max(0, f | 0), this.frames - 1), J = this.clip.names.length;
    const row = this.world.subarray(t * this.stride, t * this.stride + J * 3);
    return Array.from({ length: J }, (_, j) => [row[3 * j], row[3 * j + 1], row[3 * j + 2]]);
  }

  ghostPositions(k) { // the joints (J, 3) of keyframe k's ghost pose, in the document's units and axes
    const J = this.clip.names.length, row = this.ghostWorld[k];
    return Array.from({ length: J }, (_, j) => [row[3 * j], row[3 * j + 1], row[3 * j + 2]]);
  }

  inputPositions(f) { // the joints of the input overlay at frame f, in the input's units and axes
    const clip = this.overlay.clip, J = clip.names.length;
    const row = frameWorld(clip, Math.min(Math.max(0, f | 0), clip.frames - 1));
    return Array.from({ length: J }, (_, j) => [row[3 * j], row[3 * j + 1], row[3 * j + 2]]);
  }

  contactsAt(f) {
    const t = Math.min(f, this.frames - 1), C = this.contacts.joints.length;
    return this.contacts.joints.filter((_, c) => this.contacts.contact[t * C + c] === 1).map((j) => this.clip.names[j]);
  }
}

// A dropped glTF: its scene and first animation, drawn with its skeleton.
class GltfPanel {
  constructor(gltf, name) {
    this.kind = "gltf";
    this.name = name;
    this.colour = COLOURS[panels.length % COLOURS.length];
    this.group = new THREE.Group();
    this.group.add(gltf.scene);
    this.helper = new THREE.SkeletonHelper(gltf.scene);
    this.group.add(this.helper);
    this.bones = [];
    gltf.scene.traverse((o) => { if (o.isBone) this.bones.push(o); });
    this.mixer = new THREE.AnimationMixer(gltf.scene);
    const anim = gltf.animations[0];
    const times = anim ? anim.tracks[0].times : [0];
    this.fps = times.length > 1 ? Math.round(1 / (times[1] - times[0])) : 30;
    this.frames = anim ? Math.round(anim.duration * this.fps) + 1 : 1;
    if (anim) this.mixer.clipAction(anim).play();
    this.keyframes = [];
    this.floor = 0;
  }

  extent() { return new THREE.Box3().setFromObject(this.group); }

  setFrame(f) {
    this.mixer.setTime(Math.min(f, this.frames - 1) / this.fps);
    this.group.updateMatrixWorld(true);
  }

  jointPositions(f) { // bone world positions in metres, Y up (the glTF's own frame)
    this.setFrame(f);
    const v = new THREE.Vector3();
    return this.bones.map((b) => b.getWorldPosition(v).sub(this.group.position).toArray());
  }

  contactsAt() { return []; }
}

function addPanel(panel) {
  panels.push(panel);
  scene.add(panel.group);
  layout();
  renderLegend();
}

function layout() {
  let x = 0;
  const all = new THREE.Box3();
  for (const p of panels) {
    p.setFrame(0);
    const box = p.extent();
    if (box.isEmpty()) continue;
    p.group.position.x = x - box.min.x;
    x += box.max.x - box.min.x + MARGIN;
    all.union(box.clone().translate(new THREE.Vector3(p.group.position.x, 0, 0)));
  }
  state.frames = Math.max(1, ...panels.map((p) => p.frames));
  state.fps = panels.length ? panels[0].fps : 30;
  ui.timeline.max = String(state.frames - 1);
  grid.position.y = panels.length ? Math.min(...panels.map((p) => p.floor)) : 0;
  renderMarks();
  if (!all.isEmpty()) frameCamera(all);
  setFrame(Math.min(state.frame, state.frames - 1));
}

function frameCamera(box) {
  const centre = box.getCenter(new THREE.Vector3()), size = box.getSize(new THREE.Vector3());
  const d = Math.max(size.x, size.y, size.z, 1.5) * 0.8;
  controls.target.copy(centre);
  camera.position.copy(centre).add(new THREE.Vector3(0.75 * d, 0.45 * d, 1.05 * d));
  camera.near = d / 200;
  camera.far = d * 50;
  camera.updateProjectionMatrix();
  controls.update();
}

function renderMarks() {
  ui.marks.replaceChildren();
  const last = Math.max(state.frames - 1, 1);
  for (const p of panels) {
    for (const f of p.keyframes) {
      const mark = document.createElement("span");
      mark.style.left = `${(100 * f) / last}%`;
      mark.style.background = `#${new THREE.Color(p.colour).getHexString()}`;
      mark.title = `${p.name}: keyframe ${f}`;
      ui.marks.appendChild(mark);
    }
  }
}

function renderLegend() {
  ui.legend.replaceChildren(...panels.map((p) => {
    const li = document.createElement("li"), swatch = document.createElement("i");
    swatch.style.background = `#${new THREE.Color(p.colour).getHexString()}`;
    li.append(swatch, `${p.name} (${p.kind}, ${p.frames} frames)`);
    return li;
  }));
}

// --- loading -------------------------------------------------------------------------------------

async function inputClip(source, name) {
  if (!source) return null;
  if (source.format === "bvh") return clipFromBVH(source.text, name, source.units || "cm");
  const doc = source.document || source;
  return clipFromDoc(doc, name, doc.skeleton ? null : await getModelSkeleton());
}

async function loadJob(id) {
  status(`job ${id}: waiting`);
  let job = await api(`jobs/${encodeURIComponent(id)}`);
  while (!FINAL.has(job.status)) {
    status(`job ${id}: ${job.status}${job.progress ? ` ${job.progress.iteration}/${job.progress.total}` : ""}`);
    await new Promise((resolve) => setTimeout(resolve, POLL_MS));
    job = await api(`jobs/${encodeURIComponent(id)}`);
  }
  if (job.status !== "succeeded") throw new Error(`job ${id} ${job.status}: ${job.error?.detail ?? ""}`);
  const [result, spec] = await Promise.all([
    api(`jobs/${encodeURIComponent(id)}/result`), api(`jobs/${encodeURIComponent(id)}/input`),
  ]);
  const docs = result.motions || [result.motion];
  const keyframes = spec.kind === "inbetween" ? spec.inputs.keyframes : null;
  const source = ["reconstruct", "fit"].includes(spec.kind) ? spec.inputs.motion : null;
  for (const [i, doc] of docs.entries()) {
    const name = docs.length > 1 ? `${id.slice(0, 8)}[${i}]` : id.slice(0, 8);
    const clip = clipFromDoc(doc, name, doc.skeleton ? null : await getModelSkeleton());
    const input = source ? await inputClip(source, `${name} input`) : null;
    addPanel(new ClipPanel(clip, { kind: spec.kind, job: id, keyframes, input }));
  }
  status(`job ${id}: ${docs.length} motion${docs.length > 1 ? "s" : ""}`);
}

async function loadFile(file) {
  const name = file.name;
  const lower = name.toLowerCase();
  if (lower.endsWith(".glb") || lower.endsWith(".gltf")) {
    const data = lower.endsWith(".glb") ? await file.arrayBuffer() : await file.text();
    const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(data, "", resolve, reject));
    addPanel(new GltfPanel(gltf, name));
  } else if (lower.endsWith(".bvh")) {
    addPanel(new ClipPanel(clipFromBVH(await file.text(), name)));
  } else {
    const doc = JSON.parse(await file.text());
    const docs = doc.motions || (doc.motion ? [doc.motion] : [doc]);
    for (const [i, d] of docs.entries()) {
      const clip = clipFromDoc(d, docs.length > 1 ? `${name}[${i}]` : name, d.skeleton ? null : await getModelSkeleton());
      addPanel(new ClipPanel(clip));
    }
  }
  status(`${name}: loaded`);
}

async function guarded(what, work) {
  try {
    await work();
  } catch (exc) {
    status(`${what}: ${exc.message}`, true);
    if (exc.status === 401) ui.key.focus();
  }
}

// --- playback ------------------------------------------------------------------------------------

const state = { frame: 0, frames: 1, fps: 30, playing: false, speed: 1, time: 0 };

function setFrame(f) {
  state.frame = Math.max(0, Math.min(state.frames - 1, Math.round(f)));
  state.time = state.frame / state.fps;
  for (const p of panels) p.setFrame(state.frame);
  ui.timeline.value = String(state.frame);
  ui.frame.textContent = `frame ${state.frame} / ${state.frames - 1}`;
  invalidate();
}

function setPlaying(playing) {
  state.playing = playing;
  ui.play.textContent = playing ? "Pause" : "Play";
}

let last = performance.now();
function tick(now) {
  const dt = (now - last) / 1000;
  last = now;
  if (state.playing && state.frames > 1) {
    state.time = (state.time + dt * state.speed) % (state.frames / state.fps);
    const f = Math.floor(state.time * state.fps);
    const time = state.time;
    setFrame(f);
    state.time = time;
  }
  controls.update();
  if (dirty) {
    dirty = false;
    renderer.render(scene, camera);
  }
  requestAnimationFrame(tick);
}

ui.play.addEventListener("click", () => setPlaying(!state.playing));
ui.speed.addEventListener("change", () => { state.speed = Number(ui.speed.value); });
ui.timeline.addEventListener("input", () => { setPlaying(false); setFrame(Number(ui.timeline.value)); });
for (const box of [ui.ghosts, ui.overlay, ui.contacts]) box.addEventListener("change", () => setFrame(state.frame));
document.addEventListener("keydown", (e) => {
  if (e.target instanceof HTMLInputElement && e.target.type !== "range") return;
  if (e.code === "Space") { e.preventDefault(); setPlaying(!state.playing); }
  if (e.code === "ArrowRight") setFrame(state.frame + 1);
  if (e.code === "ArrowLeft") setFrame(state.frame - 1);
});
$("job-form").addEventListener("submit", (e) => {
  e.preventDefault();
  const id = $("job-id").value.trim();
  if (id) guarded(`job ${id}`, () => loadJob(id));
});
$("key-form").addEventListener("submit", (e) => {
  e.preventDefault();
  sessionStorage.setItem(KEY_STORAGE, ui.key.value);
  ui.key.value = "";
  status("key set");
});
ui.file.addEventListener("change", () => {
  for (const file of ui.file.files) guarded(file.name, () => loadFile(file));
});
ui.stage.addEventListener("dragover", (e) => { e.preventDefault(); ui.stage.classList.add("dragging"); });
ui.stage.addEventListener("dragleave", () => ui.stage.classList.remove("dragging"));
ui.stage.addEventListener("drop", (e) => {
  e.preventDefault();
  ui.stage.classList.remove("dragging");
  for (const file of e.dataTransfer.files) guarded(file.name, () => loadFile(file));
});

// --- start ---------------------------------------------------------------------------------------

takeKeyFromFragment();
resize();
requestAnimationFrame(tick);
const jobs = new URLSearchParams(location.search).getAll("job").filter((id) => id);
const ready = (async () => {
  for (const id of jobs) await guarded(`job ${id}`, () => loadJob(id)); // in order: panel i is job i
  if (jobs.length && panels.length) setPlaying(new URLSearchParams(location.search).get("play") !== "0");
})();

window.nemfViewer = {
  ready,
  webgl: true,
  errors,
  panels: () => panels.map((p) => ({
    name: p.name, kind: p.kind, job: p.job ?? null, frames: p.frames, fps: p.fps,
    units: p.clip ? p.clip.units : "m", colour: p.colour, offset: p.group.position.x, joints: p.clip ? p.clip.names : p.bones.map((b) => b.name),
    keyframes: p.keyframes, ghosts: p.ghosts ? p.ghosts.children.length : 0, overlay: Boolean(p.overlay),
  })),
  jointPositions: (panel, frame) => panels[panel].jointPositions(frame),
  ghostPositions: (panel, k) => panels[panel].ghostPositions(k),
  inputPositions: (panel, frame) => panels[panel].inputPositions(frame),
  contacts: (panel, frame) => panels[panel].contactsAt(frame),
  state: () => ({ frame: state.frame, frames: state.frames, playing: state.playing, speed: state.speed }),
  setFrame: (f) => { setPlaying(false); setFrame(f); renderer.render(scene, camera); dirty = false; },
  play: () => setPlaying(true),
  pause: () => setPlaying(false),
  loadFile: (file) => guarded(file.name, () => loadFile(file)),
};
