// MathJax 3 for pymdownx.arithmatex's generic output (\( \) inline, \[ \] display, inside
// .arithmatex elements only). MathJax itself is served by the site (assets/mathjax/, copied by
// docs/hooks/mathjax.py); this file must load before it. Material emits document$ on the first
// page and on every page instant navigation swaps in: typeset each one.
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"]],
    displayMath: [["\\[", "\\]"]],
    processEscapes: true,
    processEnvironments: true,
  },
  options: {
    ignoreHtmlClass: ".*|",
    processHtmlClass: "arithmatex",
  },
  startup: {
    // with Material, document$ below typesets every page; without it, MathJax does on load
    typeset: typeof document$ === "undefined",
  },
};

if (typeof document$ !== "undefined") {
  document$.subscribe(() => {
    MathJax.startup.promise.then(() => {
      MathJax.startup.output.clearCache();
      MathJax.typesetClear();
      MathJax.texReset();
      return MathJax.typesetPromise();
    });
  });
}
