#include "harness/options.h"

#include <cmath>
#include <cstdlib>
#include <sstream>

#include "datasets/error.h"

namespace vplane::harness {

std::vector<std::string> scene_option_names() {
  return {"camera", "size", "view", "up", "zoom", "eye", "target", "fov", "step", "termination", "brick"};
}
std::vector<std::string> plane_option_names() { return {"rate", "layout", "policy", "path"}; }

glm::dvec3 parse_vec3(const std::string& text, const std::string& where, const std::string& what) {
  glm::dvec3 v;
  std::istringstream in(text);
  char c1 = 0, c2 = 0;
  if (!(in >> v.x >> c1 >> v.y >> c2 >> v.z) || c1 != ',' || c2 != ',' || !in.eof() ||
      !std::isfinite(v.x + v.y + v.z))
    throw datasets::InputError(where, what + " must be three finite numbers X,Y,Z, not '" + text + "'");
  return v;
}

void parse_size(const std::string& text, const std::string& where, int& w, int& h) {
  const auto x = text.find('x');
  char* end = nullptr;
  if (x == std::string::npos) throw datasets::InputError(where, "--size must be WxH, not '" + text + "'");
  const long a = std::strtol(text.c_str(), &end, 10);
  const bool ok_a = end == text.c_str() + x;
  const long b = std::strtol(text.c_str() + x + 1, &end, 10);
  if (!ok_a || *end != '\0' || x == 0 || x + 1 == text.size())
    throw datasets::InputError(where, "--size must be WxH, not '" + text + "'");
  if (a < 1 || b < 1 || a > 65535 || b > 65535)
    throw datasets::InputError(where, "--size must be between 1x1 and 65535x65535, not '" + text + "'");
  w = static_cast<int>(a);
  h = static_cast<int>(b);
}

CompressSpec parse_compress(const std::string& text, const std::string& where) {
  CompressSpec c;
  if (text.empty() || (text[0] != 'x' && text[0] != 'y' && text[0] != 'z'))
    throw datasets::InputError(where, "compress must be x, y or z, optionally :FACTOR, not '" + text + "'");
  c.axis = text[0] - 'x';
  if (text.size() > 1) {
    char* end = nullptr;
    const long f = text[1] == ':' ? std::strtol(text.c_str() + 2, &end, 10) : 0;
    if (text[1] != ':' || *end != '\0' || f < 2 || f > 64 || (f & (f - 1)) != 0)
      throw datasets::InputError(where, "compress factor must be 2, 4, 8, 16, 32 or 64, not '" + text + "'");
    c.factor = static_cast<int>(f);
  }
  return c;
}

CameraSpec camera_from(const Args& a) {
  CameraSpec c;
  const std::string& where = a.command();
  c.kind = a.get_or("camera", "ortho-z");
  if (c.kind != "ortho-z" && c.kind != "ortho" && c.kind != "persp")
    throw datasets::InputError(where, "--camera must be ortho-z, ortho or persp");
  if (auto s = a.get("size")) {
    if (c.kind == "ortho-z") throw datasets::InputError(where, "--size does not apply to ortho-z (one pixel per voxel column)");
    parse_size(*s, where, c.width, c.height);
  }
  if (auto v = a.get("view")) c.view = parse_vec3(*v, where, "--view");
  if (auto v = a.get("up")) c.up = parse_vec3(*v, where, "--up");
  if (auto v = a.get("eye")) c.eye = parse_vec3(*v, where, "--eye");
  if (auto v = a.get("target")) c.target = parse_vec3(*v, where, "--target");
  c.zoom = a.get_double("zoom", 1.0, 1e-3, 1e3);
  c.fov = a.get_double("fov", 40.0, 0.01, 179.0);
  return c;
}

double parse_termination(const std::string& text, const std::string& where) {
  if (text == "vtk") return vtk_termination;
  char* end = nullptr;
  const double t = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || !std::isfinite(t) || t < 0.0 || t > 0.999999)
    throw datasets::InputError(where, "--termination must be a number in [0, 0.999999] or vtk, not '" + text + "'");
  return t;
}

engine::SceneOptions scene_options_from(const Args& a) {
  engine::SceneOptions o;
  if (auto t = a.get("termination")) o.termination = parse_termination(*t, a.command());
  o.step = a.get_double("step", 1.0, 1e-3, 1e3);
  o.brick = static_cast<int>(a.get_int("brick", 8, 0, 1024));
  o.shading.enabled = !a.flag("no-shading");
  return o;
}

engine::Layout parse_layout(const std::string& s, const std::string& where) {
  if (s == "compact") return engine::Layout::compact;
  if (s == "faithful") return engine::Layout::faithful;
  throw datasets::InputError(where, "layout must be compact or faithful, not '" + s + "'");
}
engine::Policy parse_policy(const std::string& s, const std::string& where) {
  if (s == "carry") return engine::Policy::carry;
  if (s == "paper") return engine::Policy::paper;
  throw datasets::InputError(where, "policy must be carry or paper, not '" + s + "'");
}
engine::PathKind parse_path(const std::string& s, const std::string& where) {
  if (s == "bayer") return engine::PathKind::bayer;
  if (s == "scan") return engine::PathKind::scan;
  throw datasets::InputError(where, "path must be bayer or scan, not '" + s + "'");
}

engine::Keep parse_keep(const std::string& s, const std::string& where) {
  if (s == "all") return engine::Keep::all;
  if (s == "visible") return engine::Keep::visible;
  throw datasets::InputError(where, "sample-buffer samples must be all or visible, not '" + s + "'");
}

engine::VpRays parse_vp_rays(const std::string& s, const std::string& where) {
  if (s == "full") return engine::VpRays::full;
  if (s == "threshold") return engine::VpRays::threshold;
  if (s == "keep") return engine::VpRays::keep;
  throw datasets::InputError(where, "vp rays must be full, threshold or keep, not '" + s + "'");
}

engine::PlaneConfig plane_config_from(const Args& a) {
  engine::PlaneConfig pc;
  pc.rate = static_cast<int>(a.get_int("rate", 8, 2, 64));
  pc.layout = parse_layout(a.get_or("layout", "compact"), a.command() + " --layout");
  pc.policy = parse_policy(a.get_or("policy", "carry"), a.command() + " --policy");
  pc.path = parse_path(a.get_or("path", "bayer"), a.command() + " --path");
  return pc;
}

std::string volume_argument(const Args& args, const std::string& expects) {
  std::string file;
  if (auto v = args.get("volume")) file = *v;
  if (args.positional().size() == 1 && file.empty()) file = args.positional()[0];
  if (args.positional().size() > (args.get("volume") || file.empty() ? 0u : 1u))
    throw datasets::InputError(args.command(), expects);
  return file;
}

}  // namespace vplane::harness
