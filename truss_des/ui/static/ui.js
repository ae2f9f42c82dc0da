// Draws every figure of the page: each <script type="application/json" class="figure-spec"> holds a
// Plotly specification built by the server (truss_des/ui/charts.py) for the element whose id is its
// data-target. No inline script exists on any page (the Content-Security-Policy forbids it).
"use strict";

function fit(target, spec) {
  // the chart's box takes the figure's height, so that a tall chart does not spill over what follows
  if (spec.layout && spec.layout.height) target.style.height = `${spec.layout.height}px`;
}

function drawFigures() {
  const specs = document.querySelectorAll("script.figure-spec");
  const drawn = [];
  for (const element of specs) {
    const target = document.getElementById(element.dataset.target);
    if (!target) continue;
    const spec = JSON.parse(element.textContent);
    fit(target, spec);
    drawn.push(Plotly.newPlot(target, spec.data, spec.layout,
                              {responsive: true, displaylogo: false}));
  }
  // figures that take the server longer (a run's strengths read its whole trace) come as JSON of their own
  for (const target of document.querySelectorAll(".figure[data-src]")) {
    target.textContent = "loading…";
    drawn.push(fetch(target.dataset.src, {headers: {accept: "application/json"}})
      .then(response => {
        if (!response.ok) throw new Error(`${target.dataset.src}: ${response.status}`);
        return response.json();
      })
      .then(spec => {
        target.textContent = "";
        fit(target, spec);
        return Plotly.newPlot(target, spec.data, spec.layout, {responsive: true, displaylogo: false});
      })
      .catch(error => {
        target.textContent = `could not draw this chart (${error.message})`;
        console.error(error.message);
        throw error;
      }));
  }
  Promise.allSettled(drawn).then(results => {
    document.body.dataset.figures = String(results.filter(r => r.status === "fulfilled").length);
  });
}

function wireSelection() {
  // "compare" buttons stay disabled until at least one run is ticked
  for (const form of document.querySelectorAll("form.compare")) {
    const button = form.querySelector("button[type=submit]");
    const update = () => {
      const ticked = form.querySelectorAll("input[name=run]:checked").length;
      button.disabled = ticked === 0;
      button.textContent = ticked ? `compare ${ticked} selected` : "compare selected";
    };
    form.addEventListener("change", update);
    update();
  }
}

document.addEventListener("DOMContentLoaded", () => {
  wireSelection();
  if (typeof Plotly !== "undefined") drawFigures();
  else document.body.dataset.figures = "0";
});
