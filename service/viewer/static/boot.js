// Starts the viewer (viewer.js) where the browser can draw with WebGL 2, which three.js needs; elsewhere
// (WebGL switched off, no graphics driver, a browser without it) the page says so, and how to get the
// results without it, instead of staying empty. window.nemfViewer.webgl tells scripts which it was.

function webglProblem() {
  if (!("WebGL2RenderingContext" in window)) return "this browser has no WebGL 2";
  try {
    const gl = document.createElement("canvas").getContext("webgl2");
    if (!gl) return "WebGL is switched off in this browser, or no graphics driver offers it";
    gl.getExtension("WEBGL_lose_context")?.loseContext(); // the probe's context is not needed again
  } catch (exc) {
    return `WebGL failed to start (${exc.message})`;
  }
  return null;
}

function unavailable(reason) {
  document.body.classList.add("no-webgl");
  document.getElementById("no-webgl-reason").textContent = reason;
  const jobs = new URLSearchParams(location.search).getAll("job").filter((id) => id);
  const list = document.getElementById("no-webgl-jobs");
  for (const id of jobs) {
    const item = document.createElement("li"), code = document.createElement("code");
    code.textContent = `GET /v1/jobs/${encodeURIComponent(id)}/result?format=glb`;
    item.append(code);
    list.append(item);
  }
  document.getElementById("no-webgl").hidden = false;
  const status = document.getElementById("status");
  status.textContent = "WebGL unavailable";
  status.classList.add("error");
  const message = `the viewer needs WebGL: ${reason}`;
  window.nemfViewer = { ready: Promise.resolve(), webgl: false, errors: [message], panels: () => [] };
}

const problem = webglProblem();
if (problem) {
  unavailable(problem);
} else {
  // the renderer can still refuse a context the probe got (a lost GPU, a blocklisted driver)
  import("./viewer.js").catch((exc) => unavailable(`the viewer could not start (${exc.message})`));
}
