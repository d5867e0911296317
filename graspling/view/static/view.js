// graspling's live view: polls the view server (graspling/view/app.py) and draws each robot namespace.
// three.js (THREE, with THREE.OrbitControls) and Chart.js (Chart) come from the system's packages.
"use strict";

const STATE_MS = 200;    // world poses, arm, skin, status
const DEPTH_MS = 500;    // the depth image (the server asks the camera for a frame at most twice a second)
const CLOUD_MS = 500;    // the decimated cloud
const ROBOTS_MS = 3000;  // which robots there are
const GEOMETRY_RETRY_MS = 1000;  // between asks for the shapes while world/state names a body they lack
const SVG = "http://www.w3.org/2000/svg";

const robots = new Map();  // namespace -> Robot
let handMap = [];
let curveChart = null;

async function getJson(url) {
  const response = await fetch(url, { cache: "no-store" });
  if (response.status === 204) return null;
  if (!response.ok) throw new Error(`${url}: ${response.status}`);
  return response.json();
}

// a text set only when it changes: any write makes the browser lay out and repaint the page again
function setText(element, text) {
  if (element.textContent !== text) element.textContent = text;
}

function quaternion(q) { return new THREE.Quaternion(q[0], q[1], q[2], q[3]); }

// ------------------------------------------------------------------------------------------ 3-D scene

function shapeMesh(shape, material) {
  const [a, b, c] = shape.size;
  let object;
  if (shape.kind === "box") {
    object = new THREE.Mesh(new THREE.BoxBufferGeometry(a, b, c), material);
  } else if (shape.kind === "sphere") {
    object = new THREE.Mesh(new THREE.SphereBufferGeometry(a / 2, 16, 12), material);
  } else if (shape.kind === "cylinder" || shape.kind === "capsule") {
    // three's cylinders stand along y, the simulator's along z
    object = new THREE.Group();
    const body = new THREE.Mesh(new THREE.CylinderBufferGeometry(a / 2, a / 2, c, 20), material);
    body.rotation.x = Math.PI / 2;
    object.add(body);
    if (shape.kind === "capsule") {
      for (const end of [-c / 2, c / 2]) {
        const cap = new THREE.Mesh(new THREE.SphereBufferGeometry(a / 2, 12, 8), material);
        cap.position.z = end;
        object.add(cap);
      }
    }
  } else if (shape.kind === "mesh" && shape.vertices) {
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.Float32BufferAttribute(shape.vertices, 3));
    geometry.setIndex(shape.triangles);
    geometry.computeVertexNormals();
    object = new THREE.Mesh(geometry, material);
  } else {
    return null;
  }
  object.position.set(...shape.position);
  object.quaternion.copy(quaternion(shape.orientation));
  return object;
}

function bodyMaterial(name) {
  if (name === "table") return new THREE.MeshLambertMaterial({ color: 0xc8b48c });
  if (name.startsWith("object/")) return new THREE.MeshLambertMaterial({ color: 0x4a90d9 });
  return new THREE.MeshLambertMaterial({ color: 0xb0b4ba });
}

class Scene3D {
  constructor(element) {
    // no antialiasing: without a GPU the browser draws in software, and 4x samples cost 4x the time
    this.renderer = new THREE.WebGLRenderer({ antialias: false });
    this.renderer.setPixelRatio(1);
    this.renderer.setSize(element.clientWidth, element.clientHeight);
    this.renderer.setClearColor(0xeef1f4);
    element.appendChild(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.scene.add(new THREE.AmbientLight(0xffffff, 0.55));
    const light = new THREE.DirectionalLight(0xffffff, 0.6);
    light.position.set(-1, 1, 2);
    this.scene.add(light);
    this.camera = new THREE.PerspectiveCamera(45, element.clientWidth / element.clientHeight, 0.01, 20);
    this.camera.up.set(0, 0, 1);  // the robot frame: z up
    this.camera.position.set(-1.15, 0.55, 0.55);
    this.controls = new THREE.OrbitControls(this.camera, this.renderer.domElement);
    this.controls.target.set(-0.3, 0.05, 0.0);
    this.controls.update();
    this.controls.addEventListener("change", () => this.render());
    this.drawn = "";  // what the last frame showed (poses, box, arm, cloud): a frame is drawn only on a change
    this.cloudSeq = 0;
    this.bodies = new Map();  // name -> Object3D
    this.geometrySeq = null;
    this.points = null;
    this.objectPoints = null;
    this.box = new THREE.LineSegments(
      new THREE.EdgesGeometry(new THREE.BoxBufferGeometry(1, 1, 1)),
      new THREE.LineBasicMaterial({ color: 0xe0b000 }));
    this.box.visible = false;
    this.goal = new THREE.Mesh(new THREE.SphereBufferGeometry(0.008, 12, 8),
      new THREE.MeshBasicMaterial({ color: 0xd0021b }));
    this.goal.visible = false;
    this.palm = new THREE.Mesh(new THREE.SphereBufferGeometry(0.006, 12, 8),
      new THREE.MeshBasicMaterial({ color: 0x2060ff }));
    this.palm.visible = false;
    // the arm as its joint readings and iKin's chain put it (the controller's model; on hardware the arm)
    this.skeleton = new THREE.Line(new THREE.BufferGeometry(),
      new THREE.LineBasicMaterial({ color: 0x1d3557, depthTest: false }));  // drawn over the links it runs in
    this.skeleton.renderOrder = 1;
    this.skeleton.visible = false;
    this.scene.add(this.box, this.goal, this.palm, this.skeleton);
    this.render();
  }

  setGeometry(geometry) {
    for (const object of this.bodies.values()) this.scene.remove(object);
    this.bodies.clear();
    for (const body of geometry.bodies) {
      const group = new THREE.Group();
      const material = bodyMaterial(body.name);
      for (const shape of body.shapes) {
        const mesh = shapeMesh(shape, material);
        if (mesh) group.add(mesh);
      }
      this.bodies.set(body.name, group);
      this.scene.add(group);
    }
    this.geometrySeq = geometry.scene_seq;
  }

  knows(names) { return names.every((name) => this.bodies.has(name)); }

  setWorld(world) {
    const present = new Set(world.names);
    for (const [name, object] of this.bodies) object.visible = present.has(name);  // an object taken away
    world.names.forEach((name, index) => {
      const object = this.bodies.get(name);
      if (!object) return;
      object.position.set(...world.positions[index]);
      object.quaternion.copy(quaternion(world.orientations[index]));
    });
  }

  setCloud(buffer) {
    this.cloudSeq += 1;
    const counts = new Uint32Array(buffer, 0, 2);
    const scene = new Float32Array(buffer, 8, counts[0] * 3);
    const object = new Float32Array(buffer, 8 + counts[0] * 12, counts[1] * 3);
    this.points = this.replacePoints(this.points, scene, 0x8a8a8a, 0.004);
    this.objectPoints = this.replacePoints(this.objectPoints, object, 0xff7f0e, 0.006);
  }

  replacePoints(previous, positions, color, size) {
    if (previous) {
      this.scene.remove(previous);
      previous.geometry.dispose();
    }
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.Float32BufferAttribute(positions, 3));
    const points = new THREE.Points(geometry, new THREE.PointsMaterial({ color, size }));
    this.scene.add(points);
    return points;
  }

  setBox(box) {
    this.box.visible = Boolean(box);
    if (box) {
      this.box.position.set(...box.center);
      this.box.scale.set(...box.size);
    }
  }

  setArm(arm) {
    this.goal.visible = Boolean(arm && arm.reach_goal);
    if (this.goal.visible) this.goal.position.set(...arm.reach_goal);
    this.palm.visible = Boolean(arm);
    if (arm) this.palm.position.set(...arm.palm_position);
    this.skeleton.visible = Boolean(arm && arm.skeleton);
    if (this.skeleton.visible) {
      this.skeleton.geometry.setAttribute("position", new THREE.Float32BufferAttribute(arm.skeleton.flat(), 3));
      this.skeleton.geometry.computeBoundingSphere();
    }
  }

  render() { this.renderer.render(this.scene, this.camera); }

  renderIfChanged(world, box, arm) {
    const shown = JSON.stringify([world && world.positions, world && world.orientations, box, arm && arm.skeleton,
      arm && arm.reach_goal, this.cloudSeq, this.geometrySeq]);
    if (shown === this.drawn) return;
    this.drawn = shown;
    this.render();
  }
}

// ------------------------------------------------------------------------------------------ a robot

function drawHand(svg) {
  const outline = document.createElementNS(SVG, "path");
  outline.setAttribute("class", "outline");
  outline.setAttribute("d",
    "M22 240 L22 120 L24 14 Q33 6 44 14 L46 100 L52 0 Q62 -6 72 0 L74 100 L80 8 Q90 2 100 8 L102 104 " +
    "L106 30 Q116 24 126 32 L124 128 L138 142 L148 136 Q172 136 176 160 L132 210 L112 240 Z");
  svg.appendChild(outline);
  const circles = new Map();
  for (const taxel of handMap) {
    const circle = document.createElementNS(SVG, "circle");
    circle.setAttribute("cx", taxel.x);
    circle.setAttribute("cy", taxel.y);
    circle.setAttribute("r", taxel.part === "palm" ? 4.5 : 2.6);
    circle.setAttribute("fill", "#ffffff");
    circle.setAttribute("stroke", "#b9a58c");
    circle.setAttribute("stroke-width", "0.6");
    circle.dataset.slot = taxel.slot;
    svg.appendChild(circle);
    circles.set(taxel.slot, circle);
  }
  return circles;
}

function taxelColour(value) {
  if (!value) return "#ffffff";
  const level = Math.min(1, value / 255);
  return `rgb(255, ${Math.round(210 - 190 * level)}, ${Math.round(80 - 80 * level)})`;
}

class Robot {
  constructor(namespace) {
    this.namespace = namespace;
    const node = document.getElementById("robot-template").content.firstElementChild.cloneNode(true);
    node.dataset.ns = namespace;
    node.querySelector(".robot-name").textContent = namespace;
    document.getElementById("robots").appendChild(node);
    this.node = node;
    this.image = node.querySelector("img.depth");
    this.imageUrl = null;
    this.scene = new Scene3D(node.querySelector(".scene3d"));
    this.taxels = drawHand(node.querySelector("svg.hand"));
    this.busy = { state: false, depth: false, cloud: false, geometry: false };
    this.names = [];
    this.geometryAskedAt = 0;
    this.depthFrame = -1;  // the camera frames shown
    this.cloudFrame = -1;
    this.depthSeq = node.querySelector(".depth-seq");
    this.litCount = node.querySelector(".lit-count");
    this.armText = node.querySelector("p.arm");
  }

  query() { return `ns=${encodeURIComponent(this.namespace)}`; }

  async once(what, work) {
    if (this.busy[what]) return;
    this.busy[what] = true;
    try { await work(); } finally { this.busy[what] = false; }
  }

  pollState() {
    return this.once("state", async () => {
      const state = await getJson(`/api/state?${this.query()}`);
      if (!state) return;
      if (state.world) {
        this.names = state.world.names;
        if (!this.scene.knows(this.names)) this.pollGeometry();
        this.scene.setWorld(state.world);
      }
      this.scene.setBox(state.box);
      this.scene.setArm(state.arm);
      this.scene.renderIfChanged(state.world, state.box, state.arm);
      this.showTaxels(state.taxels);
      this.showArm(state.arm);
      setText(this.depthSeq, state.frame_seq === null ? "(no frame yet)" : `frame ${state.frame_seq}`);
      if (state.status) showStatus(state.status);
    });
  }

  pollGeometry() {
    if (Date.now() - this.geometryAskedAt < GEOMETRY_RETRY_MS) return null;
    this.geometryAskedAt = Date.now();
    return this.once("geometry", async () => {
      const geometry = await getJson(`/api/geometry?${this.query()}`);
      if (geometry && geometry.scene_seq !== this.scene.geometrySeq) this.scene.setGeometry(geometry);
    });
  }

  pollDepth() {
    return this.once("depth", async () => {
      const response = await fetch(`/api/depth.png?${this.query()}&after=${this.depthFrame}`, { cache: "no-store" });
      if (response.status !== 200) return;  // 204: no frame newer than the one shown
      this.depthFrame = Number(response.headers.get("X-Frame-Seq"));
      const url = URL.createObjectURL(await response.blob());
      await new Promise((resolve) => { this.image.onload = resolve; this.image.onerror = resolve; this.image.src = url; });
      if (this.imageUrl) URL.revokeObjectURL(this.imageUrl);
      this.imageUrl = url;
    });
  }

  pollCloud() {
    return this.once("cloud", async () => {
      const response = await fetch(`/api/cloud?${this.query()}&after=${this.cloudFrame}`, { cache: "no-store" });
      if (response.status !== 200) return;
      this.cloudFrame = Number(response.headers.get("X-Frame-Seq"));
      this.scene.setCloud(await response.arrayBuffer());
    });
  }

  showTaxels(taxels) {
    let lit = 0;
    for (const [slot, circle] of this.taxels) {
      const value = taxels ? taxels[slot] : 0;
      if (value > 0) lit += 1;
      if (circle.dataset.value !== String(value)) {  // only the taxels that changed are repainted
        circle.dataset.value = String(value);
        circle.setAttribute("fill", taxelColour(value));
      }
    }
    setText(this.litCount, String(lit));
  }

  showArm(arm) {
    if (!arm) { setText(this.armText, "no icub/right_arm/state"); return; }
    const goal = arm.reach_goal ? ` · reach goal ${arm.reach_goal.map((v) => v.toFixed(3)).join(", ")} m` : "";
    const torso = arm.torso_joints_deg ? ` · torso ${arm.torso_joints_deg.join(", ")}°` : "";
    setText(this.armText, `palm ${arm.palm_position.map((v) => v.toFixed(3)).join(", ")} m${goal}${torso}` +
      (arm.moving ? " · moving" : ""));
  }
}

// ------------------------------------------------------------------------------------------ the experiment

function fillTable(table, rows) {
  const body = table.querySelector("tbody");
  body.replaceChildren(...rows.map((cells) => {
    const row = document.createElement("tr");
    for (const cell of cells) {
      const td = document.createElement("td");
      td.textContent = cell;
      row.appendChild(td);
    }
    return row;
  }));
}

let shownStatus = "";

function showStatus(status) {
  const text = JSON.stringify(status);
  if (text === shownStatus) return;  // the coordinator publishes once a second; the page asks 5 times
  shownStatus = text;
  document.getElementById("no-experiment").hidden = true;
  document.getElementById("experiment-body").hidden = false;
  for (const field of ["mode", "style", "phase", "object", "trials", "planned", "successes"]) {
    setText(document.getElementById(field), String(status[field]));
  }
  setText(document.getElementById("run-id"), status.run_id);
  fillTable(document.getElementById("tallies"), status.tallies.map((t) => [
    t.style, t.stage, t.condition, t.run || "—", t.attempts, t.successes,
    t.attempts ? `${Math.round(100 * t.successes / t.attempts)} %` : "—"]));
  fillTable(document.getElementById("cross-validation"), status.cross_validation.map((cv) => [
    cv.style, cv.model, cv.n_trials,
    ...["x", "y", "z"].map((axis) => cv.axes[axis] ? `${cv.axes[axis][0].toFixed(2)} ± ${cv.axes[axis][1].toFixed(2)}` : "—")]));
  showCurve(status.learning_curve);
}

function showCurve(curve) {
  const datasets = [];
  const colours = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b"];
  for (const [style, conditions] of Object.entries(curve)) {
    for (const [condition, points] of Object.entries(conditions)) {
      const colour = colours[datasets.length % colours.length];
      datasets.push({
        label: `${style} ${condition}`,
        data: points.map(([n, rate]) => ({ x: n, y: 100 * rate })),
        borderColor: colour, backgroundColor: colour, showLine: true,
      });
    }
  }
  if (!curveChart) {
    curveChart = new Chart(document.getElementById("learning-curve"), {
      type: "scatter",
      data: { datasets },
      options: {
        animation: false, responsive: false,
        scales: {
          x: { title: { display: true, text: "stage-2 trials trained on" } },
          y: { min: 0, max: 100, title: { display: true, text: "held (%)" } },
        },
      },
    });
  } else {
    curveChart.data.datasets = datasets;
    curveChart.update();
  }
}

// ------------------------------------------------------------------------------------------ main loop

async function pollRobots() {
  try {
    const { robots: namespaces } = await getJson("/api/robots");
    for (const namespace of namespaces) {
      if (!robots.has(namespace)) robots.set(namespace, new Robot(namespace));
    }
    setText(document.getElementById("connection"), `watching ${namespaces.join(", ")}`);
  } catch (error) {
    setText(document.getElementById("connection"), "the view server does not answer");
  }
}

function every(ms, work) {
  const run = () => Promise.resolve(work()).catch((error) => console.warn(`graspling view: ${error}`))
    .finally(() => setTimeout(run, ms));
  run();
}

async function start() {
  handMap = (await getJson("/api/hand")).taxels;
  await pollRobots();
  every(ROBOTS_MS, pollRobots);
  every(STATE_MS, () => Promise.all([...robots.values()].map((robot) => robot.pollState())));
  every(DEPTH_MS, () => Promise.all([...robots.values()].map((robot) => robot.pollDepth())));
  every(CLOUD_MS, () => Promise.all([...robots.values()].map((robot) => robot.pollCloud())));
}

start();
