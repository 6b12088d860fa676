#include "harness/protocol.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "datasets/error.h"
#include "datasets/phantom.h"

namespace vplane::harness {

using nlohmann::json;

namespace {

[[noreturn]] void fail(const Protocol& p, const std::string& problem) { throw datasets::InputError(p.path, problem); }

void only_keys(const Protocol& p, const json& j, const std::set<std::string>& keys, const std::string& what) {
  for (auto it = j.begin(); it != j.end(); ++it)
    if (!keys.count(it.key())) fail(p, what + ": unknown key '" + it.key() + "'");
}

double number(const Protocol& p, const json& j, const std::string& what) {
  if (!j.is_number()) fail(p, what + " must be a number");
  const double v = j.get<double>();
  if (!std::isfinite(v)) fail(p, what + " must be finite");
  return v;
}

long long integer(const Protocol& p, const json& j, const std::string& what, long long lo, long long hi) {
  if (!j.is_number_integer()) fail(p, what + " must be an integer");
  const long long v = j.get<long long>();
  if (v < lo || v > hi) fail(p, what + " must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return v;
}

std::string text(const Protocol& p, const json& j, const std::string& what) {
  if (!j.is_string()) fail(p, what + " must be a string");
  return j.get<std::string>();
}

glm::dvec3 vec3(const Protocol& p, const json& j, const std::string& what) {
  if (!j.is_array() || j.size() != 3) fail(p, what + " must be an array of three numbers");
  return {number(p, j[0], what), number(p, j[1], what), number(p, j[2], what)};
}

CompressSpec compress(const Protocol& p, const json& j, const std::string& what) {
  if (!j.is_object()) fail(p, what + " must be an object {\"axis\": \"z\", \"factor\": 2}");
  only_keys(p, j, {"axis", "factor"}, what);
  CompressSpec c;
  const std::string axis = j.contains("axis") ? text(p, j["axis"], what + ".axis") : "z";
  if (axis != "x" && axis != "y" && axis != "z") fail(p, what + ".axis must be x, y or z");
  c.axis = axis[0] - 'x';
  c.factor = j.contains("factor") ? static_cast<int>(integer(p, j["factor"], what + ".factor", 2, 64)) : 2;
  if ((c.factor & (c.factor - 1)) != 0) fail(p, what + ".factor must be a power of two");
  return c;
}

}  // namespace

Protocol parse_protocol(const std::string& json_text, const std::string& path) {
  Protocol p;
  p.path = path;
  p.dir = std::filesystem::path(path).parent_path().string();
  json j;
  try {
    j = json::parse(json_text);
  } catch (const json::exception& e) {
    std::string m = e.what();
    const auto k = m.find("] ");
    fail(p, "not valid JSON: " + (k == std::string::npos ? m : m.substr(k + 2)));
  }
  if (!j.is_object()) fail(p, "a protocol must be a JSON object");
  only_keys(p, j,
            {"volume", "tf", "camera", "rate", "layout", "policy", "path", "runs", "methods", "steps", "step",
             "termination", "brick", "shading", "out", "sb_samples", "vp_rays"},
            "protocol");
  // Volume.
  if (!j.contains("volume")) fail(p, "missing \"volume\" (a file name or {\"phantom\": \"sloth\"})");
  const json& v = j["volume"];
  if (v.is_string()) {
    p.volume_file = v.get<std::string>();
    if (p.volume_file.empty()) fail(p, "\"volume\" is empty");
  } else if (v.is_object()) {
    only_keys(p, v, {"phantom", "scale", "seed"}, "volume");
    if (!v.contains("phantom")) fail(p, "volume: missing \"phantom\"");
    p.phantom = text(p, v["phantom"], "volume.phantom");
    if (!datasets::phantom_kind_from_name(*p.phantom)) fail(p, "volume: unknown phantom '" + *p.phantom + "'");
    if (v.contains("scale")) p.phantom_scale = static_cast<int>(integer(p, v["scale"], "volume.scale", 1, 8));
    if (v.contains("seed")) p.phantom_seed = static_cast<std::uint64_t>(integer(p, v["seed"], "volume.seed", 0, INT64_MAX));
  } else {
    fail(p, "\"volume\" must be a file name or {\"phantom\": NAME, \"scale\": S, \"seed\": N}");
  }
  if (j.contains("tf")) p.tf_file = text(p, j["tf"], "tf");
  // Camera.
  if (j.contains("camera")) {
    const json& c = j["camera"];
    if (c.is_string()) {
      p.camera.kind = c.get<std::string>();
    } else if (c.is_object()) {
      only_keys(p, c, {"type", "size", "view", "up", "zoom", "eye", "target", "fov"}, "camera");
      if (!c.contains("type")) fail(p, "camera: missing \"type\"");
      p.camera.kind = text(p, c["type"], "camera.type");
      // Keys that the chosen camera would ignore are errors, not no-ops.
      const std::set<std::string> ortho_keys{"type", "size", "view", "up", "zoom"}, persp_keys{"type", "size", "up", "eye", "target", "fov"};
      const std::set<std::string> none{"type"};
      const auto& applies = p.camera.kind == "ortho" ? ortho_keys : p.camera.kind == "persp" ? persp_keys : none;
      for (auto it = c.begin(); it != c.end(); ++it)
        if (!applies.count(it.key())) fail(p, "camera: \"" + it.key() + "\" does not apply to camera type " + p.camera.kind);
      if (c.contains("size")) {
        if (!c["size"].is_array() || c["size"].size() != 2) fail(p, "camera.size must be [width, height]");
        p.camera.width = static_cast<int>(integer(p, c["size"][0], "camera.size", 1, 65535));
        p.camera.height = static_cast<int>(integer(p, c["size"][1], "camera.size", 1, 65535));
      }
      if (c.contains("view")) p.camera.view = vec3(p, c["view"], "camera.view");
      if (c.contains("up")) p.camera.up = vec3(p, c["up"], "camera.up");
      if (c.contains("eye")) p.camera.eye = vec3(p, c["eye"], "camera.eye");
      if (c.contains("target")) p.camera.target = vec3(p, c["target"], "camera.target");
      for (const auto& point : {p.camera.eye, p.camera.target})
        if (point && (std::abs(point->x) > 1e9 || std::abs(point->y) > 1e9 || std::abs(point->z) > 1e9))
          fail(p, "camera eye and target must lie within 1e9 voxels");
      if (c.contains("zoom")) p.camera.zoom = number(p, c["zoom"], "camera.zoom");
      if (c.contains("fov")) p.camera.fov = number(p, c["fov"], "camera.fov");
    } else {
      fail(p, "\"camera\" must be \"ortho-z\" or an object with a \"type\"");
    }
    if (p.camera.kind != "ortho-z" && p.camera.kind != "ortho" && p.camera.kind != "persp")
      fail(p, "camera type must be ortho-z, ortho or persp, not '" + p.camera.kind + "'");
  }
  // Sampling and the virtual plane.
  if (j.contains("rate")) p.plane.rate = static_cast<int>(integer(p, j["rate"], "rate", 2, 64));
  if (j.contains("layout")) p.plane.layout = parse_layout(text(p, j["layout"], "layout"), p.path);
  if (j.contains("policy")) p.plane.policy = parse_policy(text(p, j["policy"], "policy"), p.path);
  if (j.contains("path")) p.plane.path = parse_path(text(p, j["path"], "path"), p.path);
  if (j.contains("sb_samples")) p.sb_samples = parse_keep(text(p, j["sb_samples"], "sb_samples"), p.path);
  if (j.contains("vp_rays")) p.vp_rays = parse_vp_rays(text(p, j["vp_rays"], "vp_rays"), p.path);
  if (j.contains("step")) {
    p.scene.step = number(p, j["step"], "step");
    if (!(p.scene.step > 0.0)) fail(p, "step must be > 0");
    if (!(p.scene.step >= 1e-3 && p.scene.step <= 1e3)) fail(p, "step must be in [0.001, 1000] voxels");
  }
  if (j.contains("termination")) {
    p.scene.termination = number(p, j["termination"], "termination");
    if (!(p.scene.termination >= 0.0 && p.scene.termination < 1.0)) fail(p, "termination must be in [0, 1)");
  }
  if (j.contains("brick")) p.scene.brick = static_cast<int>(integer(p, j["brick"], "brick", 0, 1024));
  if (j.contains("shading")) {
    if (!j["shading"].is_boolean()) fail(p, "shading must be true or false");
    p.scene.shading.enabled = j["shading"].get<bool>();
  }
  if (j.contains("runs")) p.runs = static_cast<int>(integer(p, j["runs"], "runs", 1, 1000));
  if (j.contains("out")) p.out = text(p, j["out"], "out");
  // Methods.
  if (!j.contains("methods")) fail(p, "missing \"methods\"");
  if (!j["methods"].is_array() || j["methods"].empty()) fail(p, "\"methods\" must be a non-empty array");
  for (const json& m : j["methods"]) {
    const std::string name = text(p, m, "methods[]");
    const auto method = engine::method_from_name(name);
    if (!method) fail(p, "unknown method '" + name + "' (exact, vp, sb, sb-array, splat-exact, splat-vp)");
    for (auto q : p.methods)
      if (q == *method) fail(p, "method '" + name + "' listed twice");
    p.methods.push_back(*method);
  }
  // Steps.
  if (!j.contains("steps") || !j["steps"].is_array() || j["steps"].empty())
    fail(p, "\"steps\" must be a non-empty array");
  std::set<std::string> names;
  for (std::size_t i = 0; i < j["steps"].size(); ++i) {
    const json& s = j["steps"][i];
    const std::string what = "steps[" + std::to_string(i) + "]";
    if (!s.is_object()) fail(p, what + " must be an object");
    only_keys(p, s, {"name", "op", "compress", "classes", "region", "depth", "factor", "to"}, what);
    ProtocolStep st;
    if (!s.contains("op")) fail(p, what + ": missing \"op\"");
    st.op = text(p, s["op"], what + ".op");
    st.name = s.contains("name") ? text(p, s["name"], what + ".name") : st.op + std::to_string(i);
    // Names become file names and CSV fields: letters, digits, '.', '_', '-'.
    if (st.name.empty() || st.name.size() > 64 || st.name[0] == '.' ||
        st.name.find_first_not_of("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789._-") != std::string::npos)
      fail(p, what + ".name must be 1 to 64 letters, digits, '.', '_' or '-', not starting with '.'");
    if (!names.insert(st.name).second) fail(p, what + ": step name '" + st.name + "' used twice");
    auto forbid = [&](const char* key) {
      if (s.contains(key)) fail(p, what + ": \"" + key + "\" does not apply to op " + st.op);
    };
    if (st.op == "render") {
      if (i != 0) fail(p, what + ": \"render\" must be the first step, and only the first");
      if (s.contains("compress")) st.compress = compress(p, s["compress"], what + ".compress");
      for (const char* k : {"classes", "region", "depth", "factor", "to"}) forbid(k);
    } else if (st.op == "reduce" || st.op == "intensify" || st.op == "refine") {
      if (i == 0) fail(p, what + ": the first step must be \"render\"");
      forbid("compress");
      if (s.contains("region")) {
        const json& r = s["region"];
        if (!r.is_array() || r.size() != 4) fail(p, what + ".region must be [x0, y0, x1, y1]");
        std::array<int, 4> g{};
        for (int k = 0; k < 4; ++k) g[static_cast<std::size_t>(k)] = static_cast<int>(integer(p, r[k], what + ".region", 0, 65535));
        if (g[0] >= g[2] || g[1] >= g[3]) fail(p, what + ".region must have x0 < x1 and y0 < y1");
        st.region = g;
      }
      if (s.contains("depth")) {
        const json& d = s["depth"];
        if (!d.is_array() || d.size() != 2) fail(p, what + ".depth must be [d0, d1]");
        const double a = number(p, d[0], what + ".depth"), b = number(p, d[1], what + ".depth");
        if (!(a >= 0.0 && a < b && b < 1e9)) fail(p, what + ".depth must have 0 <= d0 < d1");
        st.depth = std::array<double, 2>{a, b};
      }
      if (st.op == "refine") {
        forbid("classes");
        forbid("factor");
        if (s.contains("to")) st.to = text(p, s["to"], what + ".to");
        if (st.to != "full") fail(p, what + ".to must be \"full\"");
      } else {
        forbid("to");
        if (!s.contains("factor")) fail(p, what + ": missing \"factor\"");
        st.factor = number(p, s["factor"], what + ".factor");
        if (st.op == "reduce" && !(st.factor >= 0.0 && st.factor <= 1.0)) fail(p, what + ": a reduce factor must be in [0, 1]");
        if (st.op == "intensify" && !(st.factor >= 1.0 && st.factor <= 1e6)) fail(p, what + ": an intensify factor must be in [1, 1e6]");
        if (s.contains("classes")) {
          if (!s["classes"].is_array()) fail(p, what + ".classes must be an array of class names");
          for (const json& c : s["classes"]) st.classes.push_back(text(p, c, what + ".classes[]"));
        }
      }
    } else {
      fail(p, what + ": unknown op '" + st.op + "' (render, reduce, intensify, refine)");
    }
    p.steps.push_back(std::move(st));
  }
  return p;
}

Protocol load_protocol(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw datasets::InputError(path, "cannot open");
  std::ostringstream s;
  s << in.rdbuf();
  if (!in.good() && !in.eof()) throw datasets::InputError(path, "cannot read");
  return parse_protocol(s.str(), path);
}

std::vector<ResolvedStep> resolve_steps(const Protocol& p, const engine::Scene& scene,
                                        const engine::SceneState& initial) {
  std::vector<ResolvedStep> out;
  const int w = scene.width(), h = scene.height();
  const double step = scene.options().step;
  for (std::size_t i = 0; i < p.steps.size(); ++i) {
    const ProtocolStep& s = p.steps[i];
    const std::string what = "step '" + s.name + "'";
    ResolvedStep r{&s, {}, {}};
    engine::Region g{0, 0, w, h, nullptr};
    if (s.region) {
      const auto& a = *s.region;
      if (a[2] > w || a[3] > h)
        fail(p, what + ": region [" + std::to_string(a[0]) + ", " + std::to_string(a[1]) + ", " + std::to_string(a[2]) +
                    ", " + std::to_string(a[3]) + ") is outside the " + std::to_string(w) + "x" + std::to_string(h) + " image");
      g = {a[0], a[1], a[2], a[3], nullptr};
    }
    std::uint32_t lo = 0, hi = UINT32_MAX;
    if (s.depth) {
      // In double, clamped to the depth keys' range before any cast.
      auto key = [&](double d) { return static_cast<std::uint32_t>(std::clamp(std::round(d / step), 0.0, double(INT32_MAX))); };
      lo = key((*s.depth)[0]);
      hi = key((*s.depth)[1]);
      if (lo >= hi) fail(p, what + ": the depth range holds no sample step");
    }
    if (s.op == "reduce" || s.op == "intensify") {
      r.edit.region = g;
      r.edit.key_lo = lo;
      r.edit.key_hi = hi;
      r.edit.factor = s.factor;
      for (const std::string& c : s.classes) {
        const int id = scene.tf().find(c);
        if (id < 0) {
          std::string known;
          for (int k = 0; k < scene.tf().class_count(); ++k) known += (k ? ", " : "") + scene.tf().at(k).name;
          fail(p, what + ": unknown class '" + c + "' (the transfer function has " + known + ")");
        }
        r.edit.classes.set(static_cast<std::size_t>(id));
      }
    } else if (s.op == "refine") {
      if (scene.factor(initial.base) == 1)
        fail(p, what + ": nothing to refine: the initial render already samples the full data (add \"compress\")");
      r.refinement.region = g;
      r.refinement.key_lo = lo;
      r.refinement.key_hi = hi;
      r.refinement.level = 0;
    }
    out.push_back(r);
  }
  return out;
}

}  // namespace vplane::harness
