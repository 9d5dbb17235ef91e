// The magtwin console page: the twin in 3-D from the arm's state, the field now, a field entry with its map,
// Go / Stop / Park. Everything it loads is served by magtwin (three.js vendored under /static/vendor).
// Frames: the 3-D view is the twin's world frame (z up, metres); fields arrive in the sensor frame (mT) and are
// shown in the entry's frame (world_from_sensor, nv_from_sensor from /api/info).
import * as THREE from "/static/vendor/three-subset.min.js";

const token = new URLSearchParams(location.search).get("token") || "";
const pageId = Math.random().toString(36).slice(2, 12) + Date.now().toString(36);
const $ = (id) => document.getElementById(id);
const COLORS = { target: 0x3cdc3c, predicted: 0x00a0ff, measured: 0xff5028 };
const ARROW_MAX_M = 0.12, ANCHOR_M = 0.05, ARROW_GAP_M = 0.02;
const stats = { states: 0, stamps: [], rateHz: 0, last: null, result: null, error: null, info: null,
  youControl: false, stopAnswerMs: null };
window.magtwin = stats; // read by the tests (and handy in the browser's console)

function withToken(path) { return token ? `${path}${path.includes("?") ? "&" : "?"}token=${encodeURIComponent(token)}` : path; }

async function getJSON(path) {
  const r = await fetch(withToken(path), { cache: "no-store" });
  const body = await r.json();
  if (!r.ok) throw new Error(body.error || `${r.status}`);
  return body;
}

async function post(path, body) {
  const r = await fetch(path, { method: "POST", cache: "no-store",
    headers: { "Content-Type": "application/json", "X-Magtwin-Token": token, "X-Magtwin-Page": pageId },
    body: JSON.stringify(body || {}) });
  const answer = await r.json().catch(() => ({ error: `${r.status} ${r.statusText}` }));
  if (!r.ok) throw new Error(answer.error || `${r.status}`);
  return answer;
}

// --- vectors and frames ---------------------------------------------------------------------------------------
const mul = (R, v) => [0, 1, 2].map((i) => R[i][0] * v[0] + R[i][1] * v[1] + R[i][2] * v[2]);
const mulT = (R, v) => [0, 1, 2].map((i) => R[0][i] * v[0] + R[1][i] * v[1] + R[2][i] * v[2]);
const norm = (v) => Math.hypot(v[0], v[1], v[2]);
const deg = (r) => (r * 180) / Math.PI, rad = (d) => (d * Math.PI) / 180;

function toFrame(B, frame) { // sensor-frame B into the entry's frame
  if (!B || !stats.info) return B;
  if (frame === "world") return mul(stats.info.world_from_sensor, B);
  if (frame === "nv" && stats.info.nv_from_sensor) return mul(stats.info.nv_from_sensor, B);
  return B;
}

function spherical(B) {
  const m = norm(B);
  return m > 0 ? [m, deg(Math.acos(Math.max(-1, Math.min(1, B[2] / m)))), deg(Math.atan2(B[1], B[0]))] : [0, 0, 0];
}

function entryField() { // [x, y, z] mT in the entry's frame
  if (document.querySelector("input[name=mode]:checked").value === "xyz") return ["bx", "by", "bz"].map((id) => Number($(id).value));
  const [m, t, p] = ["bm", "bt", "bp"].map((id) => Number($(id).value));
  return [m * Math.sin(rad(t)) * Math.cos(rad(p)), m * Math.sin(rad(t)) * Math.sin(rad(p)), m * Math.cos(rad(t))];
}

// --- the 3-D view ---------------------------------------------------------------------------------------------
const view = $("view");
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x2a3038);
const camera = new THREE.PerspectiveCamera(40, 1, 0.01, 20);
camera.up.set(0, 0, 1);
const controls = new THREE.OrbitControls(camera, renderer.domElement);
scene.add(new THREE.HemisphereLight(0xffffff, 0x404850, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(1, -1.5, 2);
scene.add(sun);
const grid = new THREE.GridHelper(1.2, 24, 0x5a6470, 0x3a424c);
grid.rotation.x = Math.PI / 2;
scene.add(grid);
const bodies = [];
const arrows = {};
let sensorMarker = null;

function geometryOf(s) {
  const [a, b, c] = s.size;
  let g = null;
  if (s.kind === "box") g = new THREE.BoxGeometry(2 * a, 2 * b, 2 * c);
  else if (s.kind === "sphere") g = new THREE.SphereGeometry(a, 24, 16);
  else if (s.kind === "cylinder") g = new THREE.CylinderGeometry(a, a, 2 * b, 32).rotateX(Math.PI / 2);
  else if (s.kind === "capsule") g = new THREE.CapsuleGeometry(a, 2 * b, 8, 24).rotateX(Math.PI / 2);
  else if (s.kind === "mesh") {
    g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(s.vertices), 3));
    g.setIndex(s.faces);
    g.computeVertexNormals();
  }
  return g;
}

function buildScene(desc) {
  for (let k = 0; k < desc.moving.length; k++) { const group = new THREE.Group(); scene.add(group); bodies.push(group); }
  for (const s of desc.shapes) {
    const g = geometryOf(s);
    if (!g) continue;
    const [r, gr, b] = s.rgba;
    const material = new THREE.MeshStandardMaterial({ color: new THREE.Color(r, gr, b), roughness: 0.6, metalness: 0.1,
      transparent: s.rgba[3] < 0.99, opacity: Math.max(s.rgba[3], 0.35), side: THREE.DoubleSide });
    const mesh = new THREE.Mesh(g, material);
    mesh.position.set(...s.pos);
    mesh.quaternion.set(s.quat[1], s.quat[2], s.quat[3], s.quat[0]);
    (s.body >= 0 ? bodies[s.body] : scene).add(mesh);
  }
  const sp = desc.sensor_pos_m;
  sensorMarker = new THREE.Mesh(new THREE.SphereGeometry(0.006, 16, 12), new THREE.MeshBasicMaterial({ color: 0xffdc00, depthTest: false }));
  sensorMarker.renderOrder = 10;
  sensorMarker.position.set(...sp);
  scene.add(sensorMarker);
  for (const name of Object.keys(COLORS)) arrows[name] = makeArrow(COLORS[name]);
  controls.target.set(sp[0] * 0.75, sp[1] * 0.75, sp[2] * 0.75 + 0.08); // the sensor and the arm's reach to it
  camera.position.set(sp[0] + 0.4, sp[1] - 0.7, sp[2] + 0.38);
  controls.update();
}

function makeArrow(color) { // a shaft and a head along +y, drawn over everything (the tool hides nothing)
  const material = new THREE.MeshBasicMaterial({ color, depthTest: false, transparent: true, opacity: 0.95 });
  const group = new THREE.Group();
  const shaft = new THREE.Mesh(new THREE.CylinderGeometry(0.004, 0.004, 1, 12).translate(0, 0.5, 0), material);
  const head = new THREE.Mesh(new THREE.ConeGeometry(0.011, 0.028, 16).translate(0, 0.014, 0), material);
  shaft.renderOrder = head.renderOrder = 11;
  group.add(shaft, head);
  group.visible = false;
  scene.add(group);
  return { group, shaft, head };
}

function placeArrow(arrow, origin, B_world, length) {
  if (!B_world || !(norm(B_world) > 0)) { arrow.group.visible = false; return; }
  const dir = new THREE.Vector3(...B_world).normalize();
  const shaftLength = Math.max(length - 0.028, 0.002);
  arrow.shaft.scale.set(1, shaftLength, 1);
  arrow.head.position.set(0, shaftLength, 0);
  arrow.group.position.copy(origin);
  arrow.group.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), dir);
  arrow.group.visible = true;
}

function drawState(st) {
  st.bodies.forEach((p, k) => { if (bodies[k]) { bodies[k].position.set(p[0], p[1], p[2]); bodies[k].quaternion.set(p[4], p[5], p[6], p[3]); } });
  if (!stats.info) return;
  const R = stats.info.world_from_sensor, sp = stats.info.scene.sensor_pos_m;
  const away = new THREE.Vector3(sp[0] - st.magnet_pos_m[0], sp[1] - st.magnet_pos_m[1], sp[2] - st.magnet_pos_m[2]);
  const origin = new THREE.Vector3(...sp).add(away.lengthSq() > 0 ? away.normalize().multiplyScalar(ANCHOR_M) : away);
  const fields = { target: st.B_target_mT, predicted: st.B_predicted_mT, measured: st.B_measured_mT };
  const largest = Math.max(1e-9, ...Object.values(fields).filter(Boolean).map(norm));
  // side by side (target, predicted, measured, ARROW_GAP_M apart across the line from the magnet), so that three
  // equal fields are three arrows, not one
  const up = Math.abs(away.z) < 0.9 ? new THREE.Vector3(0, 0, 1) : new THREE.Vector3(1, 0, 0);
  const side = new THREE.Vector3().crossVectors(away, up).normalize();
  Object.entries(fields).forEach(([name, B], k) => {
    const at = origin.clone().addScaledVector(side, (k - 1) * ARROW_GAP_M);
    placeArrow(arrows[name], at, B && mul(R, B), B ? Math.max(0.025, (ARROW_MAX_M * norm(B)) / largest) : 0);
  });
}

function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
}
window.addEventListener("resize", resize);
function frame() { controls.update(); renderer.render(scene, camera); requestAnimationFrame(frame); }

// --- the panel ------------------------------------------------------------------------------------------------
const fmt = (x, d = 3) => (x === null || x === undefined || !Number.isFinite(x) ? "-" : x.toFixed(d));

function fillRow(id, label, B) {
  const row = $(id), v = toFrame(B, $("frame").value);
  const cells = v ? [...v.map((x) => fmt(x)), fmt(norm(v)), ...spherical(v).slice(1).map((x) => fmt(x, 2))] : Array(6).fill("-");
  row.innerHTML = `<td>${label}</td>` + cells.map((c) => `<td>${c}</td>`).join("");
}

function showState(st) {
  stats.last = st;
  stats.youControl = !!st.you_control;
  $("status").textContent = st.status;
  $("status").className = `pill ${st.status}`;
  $("message").textContent = st.message;
  $("role").textContent = st.you_control ? "this page controls the arm" : "watching (another page controls the arm)";
  const busy = st.status === "moving" || st.status === "stopping";
  $("go").disabled = busy || !st.you_control;
  $("park").disabled = busy || !st.you_control;
  fillRow("now-target", "target", st.B_target_mT);
  fillRow("now-pred", "predicted", st.B_predicted_mT);
  fillRow("now-meas", "measured", st.B_measured_mT);
  $("moves").innerHTML = "<tr><th>time</th><th>target (mT)</th><th>angle</th><th>|B| err</th><th>s</th></tr>" +
    st.moves.map((m) => `<tr><td>${m.time}</td><td>${m.B_target_mT.map((x) => x.toFixed(2)).join(", ")}</td>` +
      `<td>${m.angle_error_deg.toFixed(3)}&deg;</td><td>${m.magnitude_error_mT.toFixed(4)}</td><td>${m.seconds}</td></tr>`).join("");
  $("refusals").innerHTML = st.refusals.map((r) => `<li>${r.time} ${escapeHtml(r.line)}</li>`).join("");
  drawState(st);
  drawMapMarker();
}

function escapeHtml(text) { return text.replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]); }

function showResult(r) {
  stats.result = r;
  stats.error = null;
  const meas = r.B_measured_mT ? `, Hall ${r.B_measured_mT.map((x) => x.toFixed(3)).join(", ")} mT` : "";
  $("result").textContent = `reached in ${r.seconds} s by ${r.method}: ${r.angle_error_deg.toFixed(3)} deg and ` +
    `${r.magnitude_error_mT.toFixed(4)} mT from the target (predicted ${r.B_predicted_mT.map((x) => x.toFixed(3)).join(", ")} mT` +
    `${meas}); ${r.within_tolerance ? "within tolerance" : "OUTSIDE tolerance"}`;
}

function showError(err) { stats.error = String(err.message || err); $("result").textContent = stats.error; }

// --- the map of directions --------------------------------------------------------------------------------------
let map = null, mapWanted = null;
const mapCanvas = $("map");

async function loadMap() {
  const m = Number($("bm").value) || norm(entryFieldSensor());
  if (!(m > 0) || m === mapWanted) return;
  mapWanted = m;
  $("map-note").textContent = `computing the map at ${m.toFixed(2)} mT...`;
  try {
    map = await getJSON(`/api/map?B_mT=${m}`);
    $("map-field").textContent = map.field_mT.toFixed(2);
    $("map-note").textContent = `${(100 * map.reachable_fraction).toFixed(0)} % of directions reached (green); ` +
      `polar angle down, azimuth across; the cross is the predicted field`;
    drawMap();
  } catch (err) { $("map-note").textContent = String(err.message || err); }
}

function entryFieldSensor() { // the entry as a sensor-frame field
  const B = entryField(), frame = $("frame").value;
  if (frame === "world" && stats.info) return mulT(stats.info.world_from_sensor, B);
  if (frame === "nv" && stats.info && stats.info.nv_from_sensor) return mulT(stats.info.nv_from_sensor, B);
  return B;
}

let marker = null; // the predicted field's cell on the map, [x, y] px

function drawMap() {
  const ctx = mapCanvas.getContext("2d"), W = mapCanvas.width, H = mapCanvas.height;
  ctx.clearRect(0, 0, W, H);
  if (!map) return;
  const rows = map.polar_deg.length, cols = map.azimuth_deg.length, cw = W / cols, ch = H / rows;
  for (let i = 0; i < rows; i++) for (let j = 0; j < cols; j++) {
    ctx.fillStyle = map.reachable[i][j] ? "#2f9e4f" : "#4a2626";
    ctx.fillRect(j * cw, i * ch, cw - 1, ch - 1);
  }
  if (!marker) return;
  const [x, y] = marker;
  ctx.strokeStyle = "#00a0ff"; ctx.lineWidth = 2;
  ctx.beginPath(); ctx.moveTo(x - 6, y); ctx.lineTo(x + 6, y); ctx.moveTo(x, y - 6); ctx.lineTo(x, y + 6); ctx.stroke();
}

function drawMapMarker() { // cell centres: azimuth_deg[j] at (j + 1/2) cell widths, polar_deg[i] likewise
  if (!map || !stats.last) return;
  const [, t, p] = spherical(stats.last.B_predicted_mT), step = map.step_deg;
  const x = ((p + 180 + step / 2) / (map.azimuth_deg.length * step)) * mapCanvas.width;
  const y = ((t + step / 2) / (map.polar_deg.length * step)) * mapCanvas.height;
  if (marker && Math.abs(marker[0] - x) < 0.5 && Math.abs(marker[1] - y) < 0.5) return;
  marker = [x, y];
  drawMap();
}

mapCanvas.addEventListener("click", (event) => {
  if (!map) return;
  const r = mapCanvas.getBoundingClientRect();
  const j = Math.floor(((event.clientX - r.left) / r.width) * map.azimuth_deg.length);
  const i = Math.floor(((event.clientY - r.top) / r.height) * map.polar_deg.length);
  if (!map.reachable[i] || !map.reachable[i][j]) { showError(new Error("that direction is not reached at this |B| in this scene")); return; }
  document.querySelector("input[name=mode][value=sph]").checked = true;
  setMode();
  $("frame").value = "sensor";
  $("bm").value = map.field_mT.toFixed(3);
  $("bt").value = map.polar_deg[i];
  $("bp").value = map.azimuth_deg[j];
});

function setMode() {
  const sph = document.querySelector("input[name=mode]:checked").value === "sph";
  $("xyz").classList.toggle("hidden", sph);
  $("sph").classList.toggle("hidden", !sph);
}
document.querySelectorAll("input[name=mode]").forEach((el) => el.addEventListener("change", setMode));
$("bm").addEventListener("change", loadMap);

// --- buttons ------------------------------------------------------------------------------------------------
$("go").addEventListener("click", async () => {
  $("result").textContent = "designing, planning, moving...";
  try { showResult(await post("/api/field", { B_mT: entryField(), frame: $("frame").value, refine: $("refine").checked })); }
  catch (err) { showError(err); }
});
$("stop").addEventListener("click", async () => {
  const t0 = performance.now();
  try { await post("/api/stop"); stats.stopAnswerMs = performance.now() - t0; } catch (err) { showError(err); }
});
$("park").addEventListener("click", async () => {
  try { await post("/api/park"); $("result").textContent = "parked"; } catch (err) { showError(err); }
});

// --- the state stream ------------------------------------------------------------------------------------------
function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws?page=${pageId}${token ? `&token=${encodeURIComponent(token)}` : ""}`);
  ws.onmessage = (event) => {
    const now = performance.now();
    stats.states += 1;
    stats.stamps.push(now);
    while (stats.stamps.length && stats.stamps[0] < now - 2000) stats.stamps.shift();
    stats.rateHz = stats.stamps.length > 1 ? (1000 * (stats.stamps.length - 1)) / (now - stats.stamps[0]) : 0;
    $("rate").textContent = `${stats.rateHz.toFixed(1)} Hz`;
    showState(JSON.parse(event.data));
  };
  ws.onclose = () => { $("role").textContent = "disconnected: reconnecting..."; setTimeout(connect, 1000); };
}

async function start() {
  try {
    const info = await getJSON("/api/info");
    stats.info = info;
    $("where").textContent = `${info.robot} arm, scene ${info.scene_name}`;
    $("frame").innerHTML = info.frames.map((f) => `<option>${f}</option>`).join("");
    $("range").textContent = `|B| ${info.field_range_mT[0].toFixed(2)}-${info.field_range_mT[1].toFixed(1)} mT`;
    const c = info.calibration;
    $("calibration").textContent = c ? `${c.file} (${c.id}, ${c.created_utc || "no date"}), residual ` +
      `${c.residual_rms_mT === null ? "-" : c.residual_rms_mT.toFixed(4)} mT RMS` : "none: the twin as drawn (no calibration file given)";
    buildScene(info.scene);
    resize();
    requestAnimationFrame(frame);
    connect();
    loadMap();
  } catch (err) { showError(err); }
}
start();
