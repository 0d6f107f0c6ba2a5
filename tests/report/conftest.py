"""Headless Debian chromium for the report's browser tests.

The browser is driven by command-line flags only (no DevTools client, no network):
``--dump-dom`` for the DOM after the load event, ``--screenshot`` for a PNG, and
``--enable-logging=stderr`` for the console messages (chromium logs every console
message, of any level, as an ``INFO:CONSOLE`` line).

Without chromium the browser tests are skipped on a developer's machine, and fail under
CI (``CI`` set), where ``.ci/run`` installs it.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pytest

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
]

# Injected into a test copy of the page: records console errors and failed loads, and
# after the load event writes, as JSON into a <pre>, whether every image decoded.
PROBE = """<script>
window.__dbbcalErrors = [];
(function () {
  const orig = console.error;
  console.error = function (...a) {
    window.__dbbcalErrors.push(a.join(' '));
    orig.apply(console, a);
  };
  window.addEventListener('error', function (e) {
    const what = e.message || (e.target && (e.target.src || e.target.href)) || '?';
    window.__dbbcalErrors.push('error: ' + what);
  }, true);
  document.addEventListener('securitypolicyviolation', function (e) {
    window.__dbbcalErrors.push('csp: ' + e.violatedDirective + ' ' + e.blockedURI);
  });
  window.addEventListener('load', function () {
    const imgs = Array.from(document.images).map(function (i) {
      return {ok: i.complete && i.naturalWidth > 0, w: i.naturalWidth, h: i.naturalHeight,
              alt: i.alt};
    });
    const sections = Array.from(document.querySelectorAll('section')).map(function (s) {
      const h = s.querySelector('h2');
      const r = s.getBoundingClientRect();
      const im = Array.from(s.querySelectorAll('img'));
      return {heading: h ? h.textContent : '', top: r.top + window.scrollY,
              height: r.height, width: r.width, images: im.length,
              images_ok: im.filter(function (i) {
                return i.complete && i.naturalWidth > 0; }).length,
              widest_image: Math.max(0, ...im.map(function (i) {
                return i.getBoundingClientRect().width; }))};
    });
    const p = document.createElement('pre');
    p.id = 'dbbcal-probe';
    p.textContent = JSON.stringify({images: imgs, errors: window.__dbbcalErrors,
                                    title: document.title,
                                    headings: document.querySelectorAll('h2').length,
                                    sections: sections,
                                    height: document.documentElement.scrollHeight});
    document.body.appendChild(p);
  });
})();
</script>"""


@dataclass
class Chromium:
    exe: str

    def run(self, url_or_path, *extra: str, timeout: float = 120.0):
        target = Path(url_or_path).resolve().as_uri() if not str(url_or_path).startswith(
            "file:") else str(url_or_path)
        with tempfile.TemporaryDirectory(prefix="dbbcal-chromium-") as profile:
            cmd = [self.exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *extra, target]
            return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                                  check=False)

    def console_lines(self, page: Path) -> list[str]:
        """Console messages chromium logged while loading ``page`` (any level)."""
        proc = self.run(page, "--enable-logging=stderr", "--v=0",
                        "--virtual-time-budget=5000", "--dump-dom")
        assert proc.returncode == 0, proc.stderr[-2000:]
        return [ln for ln in proc.stderr.splitlines() if ":CONSOLE" in ln]

    def probe(self, page: Path, workdir: Path, size: str = "1280,2000") -> dict:
        """Load a copy of ``page`` with :data:`PROBE` injected; return its JSON report."""
        html = page.read_text(encoding="utf-8")
        # the report forbids scripts (CSP); the copy allows the inline probe only
        html = html.replace("default-src 'none';",
                            "default-src 'none'; script-src 'unsafe-inline';")
        assert "<head>" in html
        html = html.replace("<head>", "<head>" + PROBE, 1)
        copy = workdir / f"probe-{page.name}"
        copy.write_text(html, encoding="utf-8")
        proc = self.run(copy, "--virtual-time-budget=5000", f"--window-size={size}",
                        "--dump-dom")
        assert proc.returncode == 0, proc.stderr[-2000:]
        m = re.search(r'<pre id="dbbcal-probe">(.*?)</pre>', proc.stdout, re.S)
        assert m, "the probe did not run: no result in the dumped DOM"
        import html as htmlmod

        return json.loads(htmlmod.unescape(m.group(1)))

    def screenshot(self, page: Path, png: Path, size: str = "1280,2000") -> Path:
        proc = self.run(page, f"--screenshot={png}", f"--window-size={size}",
                        "--virtual-time-budget=5000")
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert png.exists(), f"chromium wrote no screenshot: {proc.stderr[-2000:]}"
        return png


@pytest.fixture(scope="session")
def chromium() -> Chromium:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None and os.path.exists("/usr/bin/chromium"):
        exe = "/usr/bin/chromium"
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed; .ci/run installs the Debian package "
                        "(apt-get install -y chromium)")
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    return Chromium(exe)
