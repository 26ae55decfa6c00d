// locus-monitor's run page: draws the run's curves with Chart.js (served by the monitor itself,
// /static/chart.min.js) from /api/run/NAME/curve. When the charts are drawn, the body's
// data-rendered attribute holds the number of points plotted (what the browser test reads).
(function () {
  "use strict";
  const run = document.body.dataset.run;
  const colors = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e"];
  function line(id, title, x, series, yOptions) {
    const canvas = document.getElementById("chart-" + id);
    if (!canvas) return;
    new Chart(canvas, {
      type: "line",
      data: {
        datasets: series.map(function (s, i) {
          return {
            label: s.label,
            data: x.map(function (v, j) { return { x: v, y: s.values[j] }; })
                   .filter(function (p) { return p.y !== null; }),
            borderColor: colors[i % colors.length],
            backgroundColor: colors[i % colors.length],
            borderWidth: 1.5,
            pointRadius: 0,
            spanGaps: true,
          };
        }),
      },
      options: {
        animation: false,
        maintainAspectRatio: false,
        parsing: false,
        plugins: { title: { display: true, text: title } },
        scales: {
          x: { type: "linear", title: { display: true, text: "env steps" } },
          y: Object.assign({ beginAtZero: true }, yOptions || {}),
        },
      },
    });
  }
  fetch("/api/run/" + encodeURIComponent(run) + "/curve")
    .then(function (r) { return r.json(); })
    .then(function (c) {
      const x = c.env_steps;
      line("success", "greedy success per scenario (in-training evaluation)", x, [
        { label: "reachable", values: c.eval_success_reachable },
        { label: "unreachable", values: c.eval_success_unreachable },
        { label: "absent", values: c.eval_success_absent },
      ], { max: 1 });
      line("return", "training episodes' mean return", x,
           [{ label: "return", values: c.train_return }], { beginAtZero: false });
      line("length", "episode length", x, [
        { label: "training episodes", values: c.train_length },
        { label: "evaluation, reachable", values: c.eval_length_reachable },
      ]);
      line("speed", "env steps / s", x, [{ label: "env steps/s", values: c.env_steps_per_s }]);
      line("kl", "approx KL and clip fraction", x, [
        { label: "approx KL", values: c.approx_kl },
        { label: "clip fraction", values: c.clip_fraction },
      ]);
      document.getElementById("points").textContent = String(c.points);
      document.body.dataset.rendered = String(c.points);
    })
    .catch(function (e) { document.body.dataset.error = String(e); });
})();
