// Motions for the nemf viewer: the JSON motion document, BVH text and keyframe documents read into
// clips, and forward kinematics that follows nemf_core.motion.kinematics exactly.
//
// A clip: {name, fps, units, upAxis, names[J], parents[J], offsets (J*3), ends [{parent, offset[3]}],
//          frames T, rot (T*J*9, local rotation matrices, row-major), root (T*3),
//          trans (T*J*3 animated bone translations) or null}.
// Lengths stay in the clip's units and axes; the scene converts them to metres, Y up, for display.

export const UNIT_SCALE = { m: 1.0, cm: 0.01, mm: 0.001, in: 0.0254, ft: 0.3048 }; // metres per unit

export class MotionError extends Error {}

function fail(message) {
  throw new MotionError(message);
}

// --- rotations -----------------------------------------------------------------------------------

export function quatToMatrix(w, x, y, z, out, o) {
  const n = Math.hypot(w, x, y, z);
  if (!(n > 1e-12)) fail("zero quaternion");
  w /= n; x /= n; y /= n; z /= n;
  out[o] = 1 - 2 * (y * y + z * z); out[o + 1] = 2 * (x * y - w * z); out[o + 2] = 2 * (x * z + w * y);
  out[o + 3] = 2 * (x * y + w * z); out[o + 4] = 1 - 2 * (x * x + z * z); out[o + 5] = 2 * (y * z - w * x);
  out[o + 6] = 2 * (x * z - w * y); out[o + 7] = 2 * (y * z + w * x); out[o + 8] = 1 - 2 * (x * x + y * y);
}

function axisMatrix(axis, angle) {
  const c = Math.cos(angle), s = Math.sin(angle);
  if (axis === "X") return [1, 0, 0, 0, c, -s, 0, s, c];
  if (axis === "Y") return [c, 0, s, 0, 1, 0, -s, 0, c];
  if (axis === "Z") return [c, -s, 0, s, c, 0, 0, 0, 1];
  return fail(`bad Euler axis ${axis}`);
}

function mul3(a, ao, b, bo, out, oo) {
  // out = a @ b (3x3, row-major); out may not alias a or b
  for (let i = 0; i < 3; i++) {
    for (let j = 0; j < 3; j++) {
      out[oo + 3 * i + j] =
        a[ao + 3 * i] * b[bo + j] + a[ao + 3 * i + 1] * b[bo + 3 + j] + a[ao + 3 * i + 2] * b[bo + 6 + j];
    }
  }
}

// Intrinsic Euler angles in ``order`` ("ZXY": Rz(a) @ Rx(b) @ Ry(c)), as nemf_core.rotations.euler.
export function eulerToMatrix(angles, order, degrees, out, o) {
  const k = degrees ? Math.PI / 180 : 1;
  order = order.toUpperCase();
  let m = axisMatrix(order[0], angles[0] * k);
  for (let i = 1; i < 3; i++) {
    const next = new Array(9);
    mul3(m, 0, axisMatrix(order[i], angles[i] * k), 0, next, 0);
    m = next;
  }
  for (let i = 0; i < 9; i++) out[o + i] = m[i];
}

function sixdToMatrix(d, out, o) {
  const eps = 1e-8;
  const a = d.slice(0, 3), b = d.slice(3, 6);
  const na = Math.max(Math.hypot(...a), eps);
  const r0 = a.map((v) => v / na);
  const dot = r0[0] * b[0] + r0[1] * b[1] + r0[2] * b[2];
  const c = b.map((v, i) => v - dot * r0[i]);
  const nc = Math.max(Math.hypot(...c), eps);
  const r1 = c.map((v) => v / nc);
  const r2 = [r0[1] * r1[2] - r0[2] * r1[1], r0[2] * r1[0] - r0[0] * r1[2], r0[0] * r1[1] - r0[1] * r1[0]];
  [...r0, ...r1, ...r2].forEach((v, i) => { out[o + i] = v; });
}

// One rotation of a document in ``format`` into out[o..o+9].
export function rotationToMatrix(value, format, doc, out, o) {
  switch (format) {
    case "quat_wxyz": return quatToMatrix(value[0], value[1], value[2], value[3], out, o);
    case "quat_xyzw": return quatToMatrix(value[3], value[0], value[1], value[2], out, o);
    case "matrix": return [0, 1, 2].forEach((i) => [0, 1, 2].forEach((j) => { out[o + 3 * i + j] = value[i][j]; }));
    case "6d": return sixdToMatrix(value, out, o);
    case "euler":
      return eulerToMatrix(value, doc.euler_order || "ZXY", (doc.angle_units || "deg") === "deg", out, o);
    default: return fail(`unknown rotation_format ${format}`);
  }
}

// --- documents -----------------------------------------------------------------------------------

// A JSON motion document -> clip. ``skeleton`` (a model's: {joints, parents, offsets, end_sites, units,
// up_axis}) stands in for a missing skeleton block; the document's joints are then put in its order.
export function clipFromDoc(doc, name, skeleton = null) {
  for (const key of ["fps", "joints", "root_positions", "rotations"]) {
    if (!(key in doc)) fail(`not a JSON motion: no ${key}`);
  }
  const units = doc.units || "m";
  const format = doc.rotation_format || "quat_wxyz";
  const T = doc.root_positions.length, docJ = doc.joints.length;
  let names, parents, offsets, ends, upAxis, order, k = 1;
  if (doc.skeleton) {
    names = doc.joints.slice();
    parents = doc.skeleton.parents.slice();
    offsets = Float64Array.from(doc.skeleton.offsets.flat());
    ends = (doc.skeleton.end_sites || []).map((e) => ({ parent: names.indexOf(e.joint), offset: e.offset }));
    upAxis = doc.skeleton.up_axis || "y";
    order = names.map((_, j) => j);
  } else if (skeleton) {
    names = skeleton.joints.slice();
    parents = skeleton.parents.slice();
    k = UNIT_SCALE[skeleton.units] / UNIT_SCALE[units]; // skeleton lengths in the document's units
    offsets = Float64Array.from(skeleton.offsets.flat(), (v) => v * k);
    ends = (skeleton.end_sites || []).map((e) => ({
      parent: names.indexOf(e.joint), offset: e.offset.map((v) => v * k),
    }));
    upAxis = skeleton.up_axis || "y";
    const at = new Map(doc.joints.map((n, i) => [n, i]));
    order = names.map((n) => (at.has(n) ? at.get(n) : fail(`the motion has no joint ${n}`)));
  } else {
    return fail("a JSON motion without a skeleton block needs the model's skeleton");
  }
  const J = names.length;
  const rot = new Float64Array(T * J * 9), root = Float64Array.from(doc.root_positions.flat());
  for (let t = 0; t < T; t++) {
    for (let j = 0; j < J; j++) rotationToMatrix(doc.rotations[t][order[j]], format, doc, rot, (t * J + j) * 9);
  }
  let trans = null;
  if (doc.joint_translations) {
    trans = new Float64Array(T * J * 3);
    for (let t = 0; t < T; t++) {
      for (let j = 0; j < J; j++) trans.set(doc.joint_translations[t][order[j]], (t * J + j) * 3);
    }
  }
  if (docJ !== J) fail(`the motion has ${docJ} joints, its skeleton ${J}`);
  const predicted = predictedContacts(doc.contacts, names, T);
  return { name, fps: Number(doc.fps), units, upAxis, names, parents, offsets, ends, frames: T, rot, root, trans, predicted };
}

// A result's "contacts" block (the model's GMP: joint names and a probability per frame and joint) ->
// { joints: indices into names, probability: (T x C) flat }, or null where there is none to use.
function predictedContacts(block, names, T) {
  if (!block || !Array.isArray(block.joints) || !Array.isArray(block.probability)) return null;
  const joints = block.joints.map((n) => names.indexOf(n));
  if (joints.some((j) => j < 0) || block.probability.length !== T) return null;
  const C = joints.length, probability = new Float64Array(T * C);
  for (let t = 0; t < T; t++) probability.set(block.probability[t].slice(0, C), t * C);
  return { joints, probability };
}

// BVH text -> clip, with nemf_core.io.bvh's conventions: position channels replace the OFFSET, the root's
// are its world position, rotation channels are intrinsic Euler angles in degrees in the listed order.
export function clipFromBVH(text, name, units = null) {
  const tokens = text.split(/\s+/).filter((s) => s.length);
  let i = 0;
  const next = () => (i < tokens.length ? tokens[i++] : fail("BVH: unexpected end of file"));
  const num = () => {
    const v = Number(next());
    return Number.isFinite(v) ? v : fail(`BVH: bad number ${tokens[i - 1]}`);
  };
  if (next().toUpperCase() !== "HIERARCHY") fail("BVH: no HIERARCHY");
  const joints = [], ends = [], stack = [];
  let pending = null; // "joint" | "end"
  for (;;) {
    const tok = next();
    const up = tok.toUpperCase();
    if (up === "ROOT" || up === "JOINT") {
      joints.push({ name: next(), parent: stack.length ? stack[stack.length - 1] : -1, offset: [0, 0, 0], channels: [] });
      pending = "joint";
    } else if (up === "END") {
      next(); // Site
      ends.push({ parent: stack[stack.length - 1], offset: [0, 0, 0] });
      pending = "end";
    } else if (tok === "{") {
      stack.push(pending === "end" ? -2 : joints.length - 1);
    } else if (tok === "}") {
      stack.pop();
      if (!stack.length) break; // the root's block closed: MOTION follows
    } else if (up === "OFFSET") {
      const o = [num(), num(), num()];
      if (stack[stack.length - 1] === -2) ends[ends.length - 1].offset = o;
      else joints[joints.length - 1].offset = o;
    } else if (up === "CHANNELS") {
      const n = num();
      for (let c = 0; c < n; c++) joints[joints.length - 1].channels.push(next());
    } else if (up === "MOTION") {
      i--;
      break;
    } else {
      fail(`BVH: unexpected ${tok}`);
    }
  }
  next(); // MOTION
  if (next().toUpperCase() !== "FRAMES:") fail("BVH: no Frames:");
  const T = num();
  if (next().toUpperCase() !== "FRAME" || next().toUpperCase() !== "TIME:") fail("BVH: no Frame Time:");
  const frameTime = num();
  let fps = 1 / frameTime;
  if (Math.abs(fps - Math.round(fps)) < 1e-4) fps = Math.round(fps);
  const J = joints.length;
  const width = joints.reduce((s, j) => s + j.channels.length, 0);
  const rot = new Float64Array(T * J * 9), root = new Float64Array(T * 3), trans = new Float64Array(T * J * 3);
  const offsets = Float64Array.from(joints.flatMap((j) => j.offset));
  for (let t = 0; t < T; t++) {
    for (let j = 0; j < J; j++) {
      const joint = joints[j];
      const angles = [], order = [], pos = joint.offset.slice();
      for (const ch of joint.channels) {
        const v = num();
        const axis = ch[0].toUpperCase();
        if (ch.toLowerCase().endsWith("rotation")) { angles.push(v); order.push(axis); } else pos["XYZ".indexOf(axis)] = v;
      }
      if (order.length === 3) eulerToMatrix(angles, order.join(""), true, rot, (t * J + j) * 9);
      else {
        const m = [1, 0, 0, 0, 1, 0, 0, 0, 1];
        angles.forEach((a, q) => { const n = new Array(9); mul3(m, 0, axisMatrix(order[q], (a * Math.PI) / 180), 0, n, 0); m.splice(0, 9, ...n); });
        rot.set(m, (t * J + j) * 9);
      }
      trans.set(pos, (t * J + j) * 3);
      if (j === 0) root.set(pos, t * 3);
    }
  }
  if (width === 0) fail("BVH: no channels");
  const animated = joints.some((jt, j) => j > 0 && jt.channels.some((c) => c.toLowerCase().endsWith("position")));
  const guessed = units || (extent(offsets) > 5 ? "cm" : "m"); // BVH carries no unit; nemf writes centimetres
  return {
    name, fps, units: guessed, upAxis: "y", names: joints.map((j) => j.name), parents: joints.map((j) => j.parent),
    offsets, ends: ends.map((e) => ({ parent: e.parent, offset: e.offset })), frames: T, rot, root,
    trans: animated ? trans : null,
  };
}

function extent(offsets) {
  let s = 0;
  for (let i = 0; i < offsets.length; i += 3) s += Math.hypot(offsets[i], offsets[i + 1], offsets[i + 2]);
  return s;
}

// The poses of a keyframe document on ``clip``'s skeleton (the result of the in-betweening): for each
// keyframe, {frame, rot (J*9), root (3)}; joints and the root that a keyframe leaves out take the clip's
// pose at that frame. Lengths are converted to the clip's units; joints the clip lacks are ignored.
export function keyframePoses(doc, clip) {
  const J = clip.names.length;
  const format = doc.rotation_format || "quat_wxyz";
  const k = UNIT_SCALE[doc.units || "m"] / UNIT_SCALE[clip.units];
  const index = new Map(clip.names.map((n, j) => [n, j]));
  const docJoints = doc.joints || clip.names;
  const poses = [];
  for (const key of doc.keyframes || []) {
    const f = Math.min(Math.max(0, key.frame | 0), clip.frames - 1);
    const rot = clip.rot.slice(f * J * 9, (f + 1) * J * 9);
    const root = clip.root.slice(f * 3, f * 3 + 3);
    const given = [];
    if (Array.isArray(key.rotations)) key.rotations.forEach((r, i) => given.push([docJoints[i], r]));
    else if (key.rotations) for (const [n, r] of Object.entries(key.rotations)) given.push([n, r]);
    for (const [n, r] of given) {
      if (index.has(n)) rotationToMatrix(r, format, doc, rot, index.get(n) * 9);
    }
    if (key.root_position) key.root_position.forEach((v, a) => { root[a] = v * k; });
    poses.push({ frame: key.frame | 0, rot, root, joints: given.length });
  }
  return poses;
}

// --- forward kinematics --------------------------------------------------------------------------

// World positions of the J joints then the End Sites ((J + E) * 3, the clip's units and axes) of one pose:
// G[j] = G[parent] @ L[j]; p[j] = p[parent] + G[parent] @ offset[j]; the root at its position, as
// nemf_core.motion.kinematics.forward_kinematics.
export function poseWorld(clip, rot, root, trans = null, out = null) {
  const J = clip.names.length, E = clip.ends.length;
  const G = new Float64Array(J * 9);
  const P = out || new Float64Array((J + E) * 3);
  for (let j = 0; j < J; j++) {
    const p = clip.parents[j];
    if (p < 0) {
      G.set(rot.subarray ? rot.subarray(j * 9, j * 9 + 9) : rot.slice(j * 9, j * 9 + 9), j * 9);
      P[3 * j] = root[0]; P[3 * j + 1] = root[1]; P[3 * j + 2] = root[2];
      continue;
    }
    mul3(G, p * 9, rot, j * 9, G, j * 9);
    const src = trans || clip.offsets, so = 3 * j;
    const ox = src[so], oy = src[so + 1], oz = src[so + 2], g = p * 9;
    P[3 * j] = P[3 * p] + G[g] * ox + G[g + 1] * oy + G[g + 2] * oz;
    P[3 * j + 1] = P[3 * p + 1] + G[g + 3] * ox + G[g + 4] * oy + G[g + 5] * oz;
    P[3 * j + 2] = P[3 * p + 2] + G[g + 6] * ox + G[g + 7] * oy + G[g + 8] * oz;
  }
  clip.ends.forEach((e, i) => {
    const g = e.parent * 9, [ox, oy, oz] = e.offset, q = 3 * (J + i), p = 3 * e.parent;
    P[q] = P[p] + G[g] * ox + G[g + 1] * oy + G[g + 2] * oz;
    P[q + 1] = P[p + 1] + G[g + 3] * ox + G[g + 4] * oy + G[g + 5] * oz;
    P[q + 2] = P[p + 2] + G[g + 6] * ox + G[g + 7] * oy + G[g + 8] * oz;
  });
  return P;
}

export function frameWorld(clip, t, out = null) {
  const J = clip.names.length;
  const rot = clip.rot.subarray(t * J * 9, (t + 1) * J * 9);
  const root = clip.root.subarray(t * 3, t * 3 + 3);
  const trans = clip.trans ? clip.trans.subarray(t * J * 3, (t + 1) * J * 3) : null;
  return poseWorld(clip, rot, root, trans, out);
}

// --- foot contacts -------------------------------------------------------------------------------

const CONTACT_SPEED = 0.3; // m/s, as nemf_core.motion.profile
const FOOT = /(foot|ankle)/i;
const TOE = /(toe|ball)/i;

// Per frame and contact joint, whether the joint is in contact, by the rule that labels nemf's training
// data (nemf_core.features.representation.foot_contacts): its height above the clip's floor, less its
// standing height (here its own lowest height in the clip), under 8 cm (ankles) or 4 cm (toes), and its
// speed under 0.3 m/s. Returns {joints: [j...], contact: Uint8Array(T * C)}.
export function footContacts(clip, world) {
  const J = clip.names.length, T = clip.frames, stride = (J + clip.ends.length) * 3;
  if (clip.predicted) { // the model's predictions, where the result carries them: contact at p >= 0.5
    const { joints, probability } = clip.predicted;
    return { joints, contact: Uint8Array.from(probability, (p) => (p >= 0.5 ? 1 : 0)), predicted: true };
  }
  const joints = clip.names.map((n, j) => j).filter((j) => FOOT.test(clip.names[j]) || TOE.test(clip.names[j]));
  const up = "xyz".indexOf(clip.upAxis), m = UNIT_SCALE[clip.units];
  const contact = new Uint8Array(T * joints.length);
  if (!joints.length || T === 0) return { joints, contact };
  const lowest = joints.map((j) => {
    let low = Infinity;
    for (let t = 0; t < T; t++) low = Math.min(low, world[t * stride + 3 * j + up]);
    return low;
  });
  joints.forEach((j, c) => {
    const limit = TOE.test(clip.names[j]) ? 0.04 : 0.08;
    for (let t = 0; t < T; t++) {
      const a = Math.max(0, t - 1), b = Math.min(T - 1, t + 1);
      let d2 = 0;
      for (let x = 0; x < 3; x++) {
        const dx = world[b * stride + 3 * j + x] - world[a * stride + 3 * j + x];
        d2 += dx * dx;
      }
      const speed = (b > a ? (Math.sqrt(d2) * m * clip.fps) / (b - a) : 0);
      const height = (world[t * stride + 3 * j + up] - lowest[c]) * m;
      contact[t * joints.length + c] = height < limit && speed < CONTACT_SPEED ? 1 : 0;
    }
  });
  return { joints, contact };
}
