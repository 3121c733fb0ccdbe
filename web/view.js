// The 3-D view of a sensor's absorbed UV (photocharge view, report.html): one layer per source and
// the total, the power density per face on a log colour scale with its bar, the surface's name on
// hover, rotate (left drag), pan (right drag or shift + drag) and zoom (wheel). Faces are drawn
// from their front (normal) side only: the near housing walls let the inside show. Reads its data
// from window.photochargeViewData (the page's loader inflates it); needs THREE loaded before it.
(function () {
  "use strict";
  const D = window.photochargeViewData;
  const host = document.getElementById("photocharge-view");
  const W = () => host.clientWidth, H = () => host.clientHeight;
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  renderer.setSize(W(), H());
  host.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0xffffff);

  // Geometry: one vertex per face corner, so that each face carries its own colour.
  const nt = D.triangles.length / 3;
  const pos = new Float32Array(nt * 9), col = new Float32Array(nt * 9);
  for (let t = 0; t < nt; ++t)
    for (let k = 0; k < 3; ++k) {
      const v = D.triangles[3 * t + k];
      for (let a = 0; a < 3; ++a) pos[9 * t + 3 * k + a] = D.vertices_mm[3 * v + a];
    }
  const geom = new THREE.BufferGeometry();
  geom.setAttribute("position", new THREE.BufferAttribute(pos, 3));
  geom.setAttribute("color", new THREE.BufferAttribute(col, 3));
  geom.computeBoundingSphere();
  // Front faces only: a face is seen from the side its normal points to (the housing's into the
  // gap, the TM's outwards), so the housing walls between the camera and the gap drop away and
  // the inside shows from every direction.
  const mesh = new THREE.Mesh(geom, new THREE.MeshBasicMaterial({ vertexColors: true, side: THREE.FrontSide }));
  scene.add(mesh);

  // Viridis, ten stops linearly interpolated.
  const V = [[68, 1, 84], [72, 40, 120], [62, 74, 137], [49, 104, 142], [38, 130, 142], [31, 158, 137], [53, 183, 121], [109, 205, 89], [180, 222, 44], [253, 231, 37]];
  function viridis(x) {
    x = Math.min(1, Math.max(0, x)) * (V.length - 1);
    const i = Math.min(V.length - 2, Math.floor(x)), f = x - i;
    return V[i].map((c, a) => (c + f * (V[i + 1][a] - c)) / 255);
  }
  const DECADES = D.decades;
  let layer = 0;
  function paint() {
    const d = D.layers[layer].density;
    let max = 0;
    for (const x of d) max = Math.max(max, x);
    for (let t = 0; t < nt; ++t) {
      // Below the scale's bottom: its first colour; grey only where nothing was absorbed.
      const x = d[t] > 0 && max > 0 ? Math.max(0, 1 + Math.log10(d[t] / max) / DECADES) : -1;
      const c = x < 0 ? [0.85, 0.85, 0.85] : viridis(x);
      for (let k = 0; k < 3; ++k) col.set(c, 9 * t + 3 * k);
    }
    geom.attributes.color.needsUpdate = true;
    drawBar(max);
    render();
  }

  // The colour bar: log10 of the density over DECADES decades below the layer's maximum.
  const bar = document.getElementById("photocharge-bar");
  function drawBar(max) {
    const g = bar.getContext("2d");
    g.clearRect(0, 0, bar.width, bar.height);
    const x0 = 20, w = bar.width - 40, y0 = 4, h = 14;
    for (let i = 0; i < w; ++i) {
      const c = viridis(i / (w - 1));
      g.fillStyle = "rgb(" + c.map((v) => Math.round(255 * v)).join(",") + ")";
      g.fillRect(x0 + i, y0, 1, h);
    }
    g.fillStyle = "#000";
    g.font = "11px sans-serif";
    g.textAlign = "center";
    for (let k = 0; k <= DECADES; ++k) g.fillText(max > 0 ? (max * Math.pow(10, k - DECADES)).toExponential(0) : "0", x0 + (w * k) / DECADES, y0 + h + 13);
    // The caption is the page's text beside the bar (it wraps; a canvas would clip it).
    document.getElementById("photocharge-bar-caption").textContent =
      D.unit + "; below " + (max * Math.pow(10, -DECADES)).toExponential(0) + ": the first colour; grey: nothing absorbed";
  }

  // Camera and controls: orbit about the sensor's centre.
  const sphere = geom.boundingSphere;
  const camera = new THREE.PerspectiveCamera(35, W() / H(), sphere.radius / 100, sphere.radius * 100);
  let theta = 0.8, phi = 1.1, dist = sphere.radius * 3.2;
  const target = sphere.center.clone();
  function place() {
    camera.position.set(target.x + dist * Math.sin(phi) * Math.cos(theta), target.y + dist * Math.sin(phi) * Math.sin(theta), target.z + dist * Math.cos(phi));
    camera.up.set(0, 0, 1);
    camera.lookAt(target);
    camera.updateMatrixWorld();
  }
  function render() {
    place();
    renderer.render(scene, camera);
  }
  let drag = null;
  const el = renderer.domElement;
  const tip = document.getElementById("photocharge-tip");
  el.addEventListener("contextmenu", (e) => e.preventDefault());
  el.addEventListener("pointerdown", (e) => { drag = { x: e.clientX, y: e.clientY, pan: e.button === 2 || e.shiftKey }; });
  window.addEventListener("pointerup", () => { drag = null; });
  el.addEventListener("pointermove", (e) => {
    if (drag) {
      const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      drag.x = e.clientX;
      drag.y = e.clientY;
      if (drag.pan) {
        const s = dist / H();
        const right = new THREE.Vector3().setFromMatrixColumn(camera.matrixWorld, 0), up = new THREE.Vector3().setFromMatrixColumn(camera.matrixWorld, 1);
        target.addScaledVector(right, -dx * s).addScaledVector(up, dy * s);
      } else {
        theta -= dx * 0.01;
        phi = Math.min(Math.PI - 0.01, Math.max(0.01, phi - dy * 0.01));
      }
      render();
    }
    hover(e);
  });
  // The tooltip follows the pointer only: gone when the pointer leaves the view or the page scrolls.
  el.addEventListener("pointerleave", () => { tip.style.display = "none"; });
  window.addEventListener("scroll", () => { tip.style.display = "none"; }, { passive: true });
  el.addEventListener("wheel", (e) => {
    e.preventDefault();
    dist *= Math.exp(e.deltaY * 0.001);
    render();
  }, { passive: false });

  // Hover: the face under the pointer, its surface and density.
  const ray = new THREE.Raycaster();
  function faceAt(clientX, clientY) {
    const r = el.getBoundingClientRect();
    ray.setFromCamera(new THREE.Vector2(((clientX - r.left) / r.width) * 2 - 1, -((clientY - r.top) / r.height) * 2 + 1), camera);
    const hit = ray.intersectObject(mesh, false)[0];
    return hit ? hit.faceIndex : -1;
  }
  function hover(e) {
    const f = faceAt(e.clientX, e.clientY);
    if (f < 0) {
      tip.style.display = "none";
      return;
    }
    tip.textContent = D.surfaces[D.face_surface[f]] + ": " + D.layers[layer].density[f].toExponential(3) + " " + D.unit;
    tip.style.left = e.clientX + 12 + "px";
    tip.style.top = e.clientY + 12 + "px";
    tip.style.display = "block";
  }

  // The layer selector.
  const sel = document.getElementById("photocharge-layer");
  D.layers.forEach((l, i) => {
    const o = document.createElement("option");
    o.value = i;
    o.textContent = l.name;
    sel.appendChild(o);
  });
  sel.addEventListener("change", () => { layer = Number(sel.value); paint(); });
  window.addEventListener("resize", () => {
    renderer.setSize(W(), H());
    camera.aspect = W() / H();
    camera.updateProjectionMatrix();
    render();
  });

  // For tests and scripts: the screen point of a face's centre, and the face under a point.
  window.photochargeView = {
    data: D,
    faceCount: nt,
    screenOf(f) {
      const c = new THREE.Vector3();
      for (let k = 0; k < 3; ++k) c.add(new THREE.Vector3().fromArray(pos, 9 * f + 3 * k));
      c.multiplyScalar(1 / 3).project(camera);
      const r = el.getBoundingClientRect();
      return { x: r.left + ((c.x + 1) / 2) * r.width, y: r.top + ((1 - c.y) / 2) * r.height };
    },
    faceAt,
    setLayer(i) { sel.value = i; layer = i; paint(); },
    brightestFace() {
      const d = D.layers[layer].density;
      let best = 0;
      for (let t = 1; t < nt; ++t) if (d[t] > d[best]) best = t;
      return best;
    },
    colourOf(f) { return Array.from(col.slice(9 * f, 9 * f + 3)); },
    look(th, ph, di) { theta = th; phi = ph; if (di) dist = di; render(); },
  };
  // Open on the total, from the first of a ring of directions that shows its brightest face.
  layer = D.layers.length - 1;
  sel.value = layer;
  paint();
  const v = window.photochargeView, best = v.brightestFace();
  for (const ph of [1.1, 2.0, 0.4])
    for (let k = 0; k < 8; ++k) {
      v.look(0.8 + (k * Math.PI) / 4, ph);
      const p = v.screenOf(best);
      if (v.faceAt(p.x, p.y) === best) return;
    }
  v.look(0.8, 1.1);
})();
