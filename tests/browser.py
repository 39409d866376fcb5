"""What the tests that look at a served page share: free loopback ports, waiting for a server, and headless Chromium
(Debian's `chromium`, driven by Playwright through its executable: Playwright's own browser builds are never used)."""

import contextlib
import shutil
import socket
import time
import urllib.request

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# A headless browser that reaches nothing but the page it is sent to.
CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
# WebGL (the Rerun web viewer draws with wgpu on WebGL2) on the CPU: ANGLE over SwiftShader.
SOFTWARE_GL_FLAGS = ["--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
VIEWPORT = {"width": 1400, "height": 900}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_is_free(port: int) -> bool:
    """Whether a new server could listen on 127.0.0.1:<port> (as servers do, with SO_REUSEADDR: a closed
    connection's TIME_WAIT does not hold the port, a listening socket does)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
            s.listen()
        except OSError:
            return False
    return True


def wait_for_http(url: str, process, timeout: float = 180.0) -> None:
    """Until `url` answers (any HTTP status), while `process` (a Popen) still runs."""
    deadline = time.time() + timeout
    while True:
        try:
            urllib.request.urlopen(url, timeout=5).close()
            return
        except urllib.error.HTTPError:
            return
        except OSError:
            pass
        assert process.poll() is None, f"the server exited with {process.returncode} before {url} answered"
        assert time.time() < deadline, f"{url} did not answer within {timeout:.0f} s"
        time.sleep(0.5)


@contextlib.contextmanager
def chromium_page(user_data_dir, extra_flags=()):
    """A Playwright page of headless Chromium with a new empty profile; requests leave only for 127.0.0.1."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(user_data_dir), executable_path=CHROMIUM, headless=True, args=CHROMIUM_FLAGS + list(extra_flags),
            viewport=VIEWPORT)
        try:
            page = context.new_page()
            page.route("**/*", lambda route: route.continue_() if route.request.url.startswith(
                ("http://127.0.0.1", "ws://127.0.0.1")) else route.abort())
            yield page
        finally:
            context.close()
