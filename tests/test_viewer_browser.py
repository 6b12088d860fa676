#!/usr/bin/python3
"""The viewer's page in headless Chromium (Debian chromium, chromium-driver,
python3-selenium): load it, wait for the final image, drag a region, apply a
reduction, check that the image changed inside the region only and that the
edit's time and counters arrived, compare with the exact re-render, undo,
and see the image restored bit for bit.

usage: test_viewer_browser.py VPLANE [SCREENSHOT.png]
"""
import json
import os
import subprocess
import sys
import time
import urllib.request

from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By

failures = []
checks = 0


def check(ok, what):
    global checks
    checks += 1
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    if not ok:
        failures.append(what)


def wait(pred, what, timeout=60.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    raise TimeoutError("timed out waiting for " + what)


def main():
    vplane = sys.argv[1]
    shot = sys.argv[2] if len(sys.argv) > 2 else None
    server = subprocess.Popen([vplane, "serve", "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    driver = None
    try:
        line = server.stdout.readline().strip()  # "vplane: serving http://127.0.0.1:PORT/"
        check(line.startswith("vplane: serving http://127.0.0.1:"), "server prints its loopback address: " + line)
        url = line.split()[-1]
        opts = webdriver.ChromeOptions()
        for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                  "--window-size=1280,1000", "--force-color-profile=srgb", "--disable-extensions"):
            opts.add_argument(a)
        opts.binary_location = "/usr/bin/chromium"
        driver = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)
        driver.set_script_timeout(30)
        driver.get(url)
        js = driver.execute_script

        def state():
            with urllib.request.urlopen(url + "api/state") as r:
                return json.loads(r.read())

        # The final image: the preview finished, and the page shows its version.
        wait(lambda: "full data" in driver.find_element(By.ID, "progress").text, "the final image")
        wait(lambda: js("return window.vplane.version") == state()["version"], "the page to show the last image")
        check(js("return window.vplane.width") == 128 and js("return window.vplane.height") == 197, "image 128 x 197")
        classes = [e.get_attribute("value") for e in driver.find_elements(By.CSS_SELECTOR, ".cls")]
        check(classes == ["lung", "fat", "skin", "soft", "heart", "bone"], "classes listed: " + ",".join(classes))

        def pixels():
            return js("const c = document.getElementById('image');"
                      "return Array.from(c.getContext('2d').getImageData(0, 0, c.width, c.height).data);")

        before = pixels()
        # Drag columns 10..109, rows 68..131.
        canvas = driver.find_element(By.ID, "image")
        scale = js("return window.vplane.scale")
        w, h = canvas.size["width"], canvas.size["height"]

        def at(px, py):  # offsets from the element's centre, as WebDriver takes them
            return int((px + 0.5) * scale - w / 2), int((py + 0.5) * scale - h / 2)

        ActionChains(driver).move_to_element_with_offset(canvas, *at(10, 68)).click_and_hold() \
            .move_to_element_with_offset(canvas, *at(109, 131)).release().perform()
        region = driver.find_element(By.ID, "region").text
        check(region == "[10, 68, 110, 132)", "dragged region " + region)
        for name in ("skin", "fat", "soft"):
            driver.find_element(By.CSS_SELECTOR, f".cls[value={name}]").click()
        js("const f = document.getElementById('factor'); f.value = 0; f.dispatchEvent(new Event('input'));")
        version = js("return window.vplane.version")
        driver.find_element(By.ID, "apply").click()
        wait(lambda: js("return !window.vplane.busy && window.vplane.version !== arguments[0]", version), "the edit")
        check(driver.find_element(By.ID, "error").text == "", "no error shown")
        cells = {e.get_attribute("data-key"): e.text for e in driver.find_elements(By.CSS_SELECTOR, "#result td[data-key]")}
        check(cells.get("time", "").endswith(" ms"), "edit time shown: " + cells.get("time", "-"))
        check(int(cells.get("pixels touched", "0")) > 0, "pixels touched shown: " + cells.get("pixels touched", "-"))
        check(int(cells.get("cells written", "0")) > 0, "cells written shown: " + cells.get("cells written", "-"))
        check("rays continued" in cells and "error bound (largest pixel)" in cells, "rays continued and error bound shown")
        after = pixels()
        def in_region(i):
            x, y = (i // 4) % 128, (i // 4) // 128
            return 10 <= x < 110 and 68 <= y < 132

        outside = sum(1 for i in range(len(before)) if before[i] != after[i] and not in_region(i))
        inside = sum(1 for i in range(len(before)) if before[i] != after[i] and in_region(i))
        check(outside == 0, f"image unchanged outside the region ({outside} values changed)")
        check(inside > 1000, f"image changed inside the region ({inside} values)")

        # The exact re-render beside it.
        driver.find_element(By.ID, "compare").click()
        wait(lambda: "exact re-render" in driver.find_element(By.ID, "comparison").text, "the comparison")
        comp = driver.find_element(By.ID, "comparison").text
        check("pixels outside bound 0" in comp, "compared with exact: " + comp.replace("\n", "; "))
        wait(lambda: js("return !window.vplane.busy && window.vplane.diffVersion > 0"), "the difference image")
        if shot:
            os.makedirs(os.path.dirname(os.path.abspath(shot)), exist_ok=True)
            driver.save_screenshot(shot + ".tmp.png")
            os.replace(shot + ".tmp.png", shot)
            print("wrote " + shot)
        driver.find_element(By.ID, "compare").click()

        # A bad edit shows one error line and changes nothing.
        driver.find_element(By.ID, "usedepth").click()
        js("document.getElementById('d0').value = 40; document.getElementById('d1').value = 20;")
        driver.find_element(By.ID, "apply").click()
        err = wait(lambda: driver.find_element(By.ID, "error").text, "the error line")
        check("depth must have 0 <= d0 < d1" in err and "\n" not in err, "bad edit refused on the page: " + err)
        check(pixels() == after and len(state()["edits"]) == 1, "a refused edit changes nothing")
        driver.find_element(By.ID, "usedepth").click()

        # Undo: the image before the edit, bit for bit.
        version = js("return window.vplane.version")
        driver.find_element(By.ID, "undo").click()
        wait(lambda: js("return !window.vplane.busy && window.vplane.version !== arguments[0]", version), "the undo")
        check(pixels() == before, "undo restores the image bit for bit")
        check(state()["edits"] == [], "no edit left after undo")
    finally:
        if driver is not None:
            driver.quit()
        server.terminate()
        server.wait(timeout=10)
    print(f"{checks - len(failures)} passed, {len(failures)} failed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
