#include "viewer/session.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <stdexcept>
#include <string_view>
#include <utility>

#include <tbb/parallel_for.h>

#include "datasets/error.h"
#include "engine/progressive.h"
#include "harness/image_io.h"
#include "harness/protocol.h"
#include "harness/protocol_runner.h"
#include "harness/scene_setup.h"

namespace vplane::viewer {

namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

// Undo keeps the states before the last edits, up to this many and bytes.
constexpr std::size_t undo_depth = 32;
constexpr std::size_t undo_bytes = std::size_t(1) << 30;

[[noreturn]] void refuse(const std::string& problem) { throw datasets::InputError("request", problem); }

json parse_body(const std::string& body) {
  json j;
  try {
    j = json::parse(body);
  } catch (const json::exception& e) {  // syntax, or a number out of range (1e400)
    const std::string m = e.what();
    const auto k = m.find("] ");
    refuse("not valid JSON: " + (k == std::string::npos ? m : m.substr(k + 2)));
  }
  if (!j.is_object()) refuse("the body must be a JSON object");
  return j;
}

// A protocol error about steps[1] (the request's step behind the initial
// render) is about "the edit"; the rest of the message is the protocol's.
[[noreturn]] void rethrow_for_request(const datasets::InputError& e) {
  std::string m = e.what();
  const std::string prefix = "request: ";
  if (m.rfind(prefix, 0) == 0) m = m.substr(prefix.size());
  static const std::pair<const char*, const char*> names[] = {
      {"steps[1].", ""}, {"steps[1]: ", ""}, {"steps[1]", "the edit"}, {"step 'edit': ", ""}};
  for (const auto& [from, to] : names)
    if (const auto k = m.find(from); k != std::string::npos) {
      m.replace(k, std::string_view(from).size(), to);
      break;
    }
  refuse(m);
}

double seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

json counters_json(const engine::Counters& c) {
  return {{"samples", c.samples},
          {"pixels", c.pixels},
          {"cells_written", c.cells_written},
          {"continued", c.continued},
          {"nodes_visited", c.nodes_visited}};
}

bool is_ray_method(engine::Method m) {
  return m == engine::Method::vp || m == engine::Method::sb || m == engine::Method::sb_array || m == engine::Method::exact;
}

}  // namespace

Session::Session(Source source)
    : source_(std::move(source)), pyramid_(source_.volume, std::clamp(source_.levels, 0, 6)) {
  std::lock_guard<std::mutex> lock(requests_);
  start(settings_);
}

Session::~Session() { halt(); }

json Session::protocol_for(const Settings& s, const std::vector<json>& steps) const {
  json p = {{"volume", source_.volume_json},
            {"camera", s.camera},
            {"rate", s.rate_json},
            {"methods", json::array({std::string(engine::method_name(s.method))})},
            {"runs", 1},
            {"steps", json::array()}};
  if (source_.tf_file) p["tf"] = *source_.tf_file;
  p["steps"].push_back({{"name", "initial"}, {"op", "render"}});
  for (const json& st : steps) p["steps"].push_back(st);
  return p;
}

void Session::start(const Settings& requested) {
  // Everything that can fail first, into locals: a refused configuration
  // leaves the running one as it is.
  harness::Protocol p;
  try {
    p = harness::parse_protocol(protocol_for(requested, {}).dump(), "request");
  } catch (const datasets::InputError& e) {
    rethrow_for_request(e);
  }
  Settings s = requested;
  s.rate = p.plane.rate;
  s.rate_json = s.rate;
  const engine::Camera camera = harness::make_camera(p.camera, *source_.volume, "request");
  // The viewer holds up to three structures of the image at once (the
  // renderer, the state before an edit for undo, and an exact renderer to
  // compare with), more than check_memory's one: images are capped instead.
  if (double(camera.width()) * camera.height() > double(max_pixels))
    refuse("the viewer shows at most " + std::to_string(max_pixels) + " pixels (2048 x 2048), not " +
           std::to_string(camera.width()) + " x " + std::to_string(camera.height()));
  const int top = pyramid_.levels() - 1;
  std::vector<engine::LevelSpec> levels;
  // Each level's octree leaves as wide in the volume as level 0's (as
  // `vplane progressive`), so that the first image skips empty space as finely.
  for (int l = 0; l <= top; ++l)
    levels.push_back({pyramid_.level(l), 1 << l, "L" + std::to_string(l), std::max(2, p.scene.brick >> l)});
  std::unique_ptr<engine::Scene> scene;
  std::unique_ptr<engine::Renderer> renderer;
  try {
    scene = std::make_unique<engine::Scene>(camera, std::move(levels), source_.tf, p.scene);
    harness::check_memory(*scene, s.method, p.plane, engine::Keep::all, "request");
    engine::SceneState st;
    st.base = top;
    engine::RendererOptions ro;
    ro.plane = p.plane;
    renderer = engine::make_renderer(s.method, *scene, st, ro);
  } catch (const std::invalid_argument& e) {
    refuse(e.what());
  }

  halt();
  applied_.clear();  // the renderers kept for undo refer to the old scene: first
  renderer_ = std::move(renderer);
  {
    std::lock_guard<std::mutex> lock(published_);
    scene_ = std::move(scene);
    settings_ = s;
    width_ = scene_->width();
    height_ = scene_->height();
    last_ = nullptr;
    comparison_ = nullptr;
    diff_ = {};
    edits_ = json::array();
    steps_.clear();
    can_undo_ = false;
    progress_ = {{"running", true}, {"level", top}, {"levels", top}, {"fraction", 0.0}};
  }
  stop_ = false;
  engine::Renderer* r = renderer_.get();
  worker_ = std::thread([this, r, top] {
    engine::ProgressiveOptions o;
    o.schedule = engine::Schedule::segments;
    // The bound's rounds from the start: the progress bar reads the bound,
    // which the estimate order logs only after its phase.
    o.estimate_first = false;
    engine::ProgressiveHooks h;
    h.stop = [this] { return stop_.load(); };
    double first_bound = -1.0;
    const auto t0 = Clock::now();
    auto progress = [&](const engine::AnytimePoint& a, bool running) {
      double fraction = top > 0 ? double(top - a.level) / top : 1.0;
      if (std::isfinite(a.bound)) {
        if (first_bound < 0.0) first_bound = a.bound;
        fraction = first_bound > 0.0 ? std::clamp(1.0 - a.bound / first_bound, 0.0, 1.0) : 1.0;
      }
      return json{{"running", running},
                  {"level", a.level},
                  {"levels", top},
                  {"fraction", running ? fraction : 1.0},
                  {"work_s", a.elapsed_s},
                  {"elapsed_s", seconds(Clock::now() - t0)},
                  {"samples", a.samples},
                  {"bound", std::isfinite(a.bound) ? json(a.bound) : json(nullptr)}};
    };
    h.point = [&](const engine::Renderer& rr, const engine::AnytimePoint& a) { publish(rr, progress(a, true)); };
    try {
      const engine::ProgressiveResult res = engine::run_progressive(*r, o, h);
      json pr = progress(res.log.back(), false);
      pr["stopped_by"] = res.stopped_by;
      if (res.stopped_by != "level 0") pr["fraction"] = progress(res.log.back(), true)["fraction"];
      publish(*r, pr);
    } catch (const std::exception& e) {
      std::lock_guard<std::mutex> lock(published_);
      progress_ = {{"running", false}, {"error", e.what()}};
    }
  });
}

void Session::halt() {
  stop_ = true;
  if (worker_.joinable()) worker_.join();
  stop_ = false;
}

void Session::wait_idle() {
  std::lock_guard<std::mutex> lock(requests_);
  if (worker_.joinable()) worker_.join();
}

void Session::publish(const engine::Renderer& r, const json& progress) {
  Picture pic;
  pic.png = harness::png_over_black(r.scene().width(), r.scene().height(), r.image());
  std::lock_guard<std::mutex> lock(published_);
  pic.version = ++version_;
  image_ = std::move(pic);
  if (!progress.is_null()) progress_ = progress;
}

json Session::bound_of(const engine::Renderer& r) const {
  const engine::Scene& sc = r.scene();
  const int w = sc.width(), h = sc.height();
  std::vector<double> row_max(static_cast<std::size_t>(h), 0.0);
  tbb::parallel_for(0, h, [&](int y) {
    double m = 0.0;
    for (int x = 0; x < w; ++x) m = std::max(m, r.rounding_bound(x, y));
    row_max[static_cast<std::size_t>(y)] = m;
  });
  double rounding = 0.0;
  for (double v : row_max) rounding = std::max(rounding, v);
  // Rays that stop early leave out at most the termination threshold, and
  // the plane's net may close a cell early (1/N), as the protocol's check.
  const double cells = double(settings_.rate) * settings_.rate;
  const double slack =
      r.method() == engine::Method::vp && sc.options().termination > 0.0 ? sc.options().termination + 1.0 / cells : 0.0;
  return {{"rounding", rounding}, {"slack", slack}, {"max", rounding + slack}};
}

// After a change to the applied edits: what the page lists (the last
// `listed` of them), whether undo can go back, the protocol's steps.
void Session::publish_edits() {
  json list = json::array();
  const std::size_t from = applied_.size() > listed ? applied_.size() - listed : 0;
  for (std::size_t k = from; k < applied_.size(); ++k) list.push_back(applied_[k].result);
  std::vector<json> steps;
  for (const Applied& a : applied_)
    if (a.step["op"] != "refine") steps.push_back(a.step);
  std::lock_guard<std::mutex> pl(published_);
  edits_ = std::move(list);
  edit_count_ = applied_.size();
  steps_ = std::move(steps);
  can_undo_ = !applied_.empty() && applied_.back().before != nullptr;
  last_ = applied_.empty() ? json(nullptr) : applied_.back().result;
  comparison_ = nullptr;
  diff_ = {};
}

json Session::edit(const std::string& body) {
  std::lock_guard<std::mutex> lock(requests_);
  json step = parse_body(body);
  if (step.contains("name")) refuse("\"name\" is the server's to give");
  step["name"] = "edit";
  harness::Protocol p;
  std::vector<harness::ResolvedStep> rs;
  try {
    p = harness::parse_protocol(protocol_for(settings_, {step}).dump(), "request");
    // Against the first image's level (the worker may be changing the rest of the state).
    engine::SceneState initial;
    initial.base = scene_->levels() - 1;
    rs = harness::resolve_steps(p, *scene_, initial);
  } catch (const datasets::InputError& e) {
    rethrow_for_request(e);
  }
  const harness::ResolvedStep& r = rs.back();
  const std::string op = r.step->op;  // as the protocol read it
  step["name"] = op + std::to_string(next_name_);

  halt();
  auto before = renderer_->clone();
  engine::Counters c;
  const auto t0 = Clock::now();
  try {
    if (op == "refine")
      renderer_->refine(r.refinement, c);
    else
      renderer_->edit(r.edit, c);
  } catch (const std::invalid_argument& e) {
    renderer_ = std::move(before);  // nothing changed
    refuse(e.what());
  } catch (...) {
    renderer_ = std::move(before);  // whatever failed (memory, say), the state before
    publish(*renderer_, nullptr);
    throw;
  }
  const double s = seconds(Clock::now() - t0);
  ++next_name_;

  json result = {{"name", step["name"]}, {"op", op}, {"method", engine::method_name(settings_.method)},
                 {"seconds", s}, {"counters", counters_json(c)}, {"bound", bound_of(*renderer_)}};
  // Undo: the state before, within a depth and a byte budget (oldest go first).
  applied_.push_back({step, result, std::move(before)});
  std::size_t bytes = 0, kept = 0;
  for (const Applied& a : applied_)
    if (a.before) bytes += a.before->bytes().total(), ++kept;
  for (std::size_t k = 0; k + 1 < applied_.size() && (kept > undo_depth || bytes > undo_bytes); ++k) {
    if (!applied_[k].before) continue;
    bytes -= applied_[k].before->bytes().total();
    --kept;
    applied_[k].before.reset();
  }
  publish_edits();
  publish(*renderer_, nullptr);
  return result;
}

json Session::undo() {
  std::lock_guard<std::mutex> lock(requests_);
  if (applied_.empty()) refuse("nothing to undo");
  if (!applied_.back().before) refuse("nothing to undo: the state before the last edit was dropped (undo keeps " +
                                      std::to_string(undo_depth) + " states and 1 GiB)");
  halt();
  renderer_ = std::move(applied_.back().before);
  const json undone = applied_.back().result;
  applied_.pop_back();
  publish_edits();
  publish(*renderer_, nullptr);
  return {{"undone", undone["name"]}};
}

json Session::reset() {
  std::lock_guard<std::mutex> lock(requests_);
  start(settings_);
  return {{"reset", true}};
}

json Session::configure(const std::string& body) {
  std::lock_guard<std::mutex> lock(requests_);
  const json j = parse_body(body);
  Settings s = settings_;
  for (auto it = j.begin(); it != j.end(); ++it)
    if (it.key() != "method" && it.key() != "rate" && it.key() != "camera")
      refuse("unknown key '" + it.key() + "' (method, rate, camera)");
  if (j.contains("method")) {
    if (!j["method"].is_string()) refuse("\"method\" must be a string");
    const auto m = engine::method_from_name(j["method"].get<std::string>());
    if (!m || !is_ray_method(*m))
      refuse("method must be vp, sb, sb-array or exact, not '" + j["method"].dump() + "'");
    s.method = *m;
  }
  if (j.contains("rate")) s.rate_json = j["rate"];  // checked as a protocol's "rate"
  if (j.contains("camera")) s.camera = j["camera"];
  start(s);  // validates everything (as a protocol) before it changes anything
  return {{"configured", true}};
}

json Session::compare() {
  std::lock_guard<std::mutex> lock(requests_);
  {
    std::lock_guard<std::mutex> pl(published_);
    if (progress_.value("running", false))
      refuse("the preview is still refining: compare once it has finished (or an edit has stopped it)");
  }
  halt();
  engine::SceneState st;
  st.base = 0;
  st.edits = renderer_->state().edits;
  auto exact = engine::make_renderer(engine::Method::exact, *scene_, st);
  engine::Counters c;
  const auto t0 = Clock::now();
  exact->render(c);
  const double s = seconds(Clock::now() - t0);
  const std::vector<glm::vec4> truth = exact->image(), shown = renderer_->image();
  const harness::ImageError e = harness::image_error(shown, truth);
  const json bound = bound_of(*renderer_);
  // Pixels farther from exact than the plane's bound: a statement about the
  // full data, so only once the preview has taken every pixel there.
  bool complete;
  {
    std::lock_guard<std::mutex> pl(published_);
    complete = progress_.value("stopped_by", std::string()) == "level 0";
  }
  json outside = nullptr;
  if (complete && settings_.method == engine::Method::vp)
    outside = harness::count_outside_bound(*scene_, st, shown, truth, settings_.rate * settings_.rate);
  json result = {{"exact_seconds", s},
                 {"exact_samples", c.samples},
                 {"rmse", e.rmse},
                 {"max_error", e.max_abs},
                 {"bound", bound},
                 {"outside_bound", outside},
                 {"at_full_data", complete}};
  Picture d;
  d.png = harness::png_over_black(width_, height_, harness::error_image(shown, truth, 16.0f));
  {
    std::lock_guard<std::mutex> pl(published_);
    d.version = ++version_;
    diff_ = std::move(d);
    comparison_ = result;
  }
  return result;
}

json Session::state() const {
  json classes = json::array();
  for (int k = 0; k < source_.tf.class_count(); ++k) {
    const datasets::MaterialClass& m = source_.tf.at(k);
    classes.push_back({{"name", m.name}, {"colour", {m.colour.r, m.colour.g, m.colour.b}}, {"range", {m.lo, m.hi}}});
  }
  const datasets::Dims d = source_.volume->dims();
  std::lock_guard<std::mutex> lock(published_);
  return {{"volume", source_.name},
          {"dims", {d.x, d.y, d.z}},
          {"width", width_},
          {"height", height_},
          {"classes", classes},
          {"method", engine::method_name(settings_.method)},
          {"rate", settings_.rate},
          {"camera", settings_.camera},
          {"methods", {"vp", "sb", "sb-array", "exact"}},
          {"progress", progress_},
          {"last", last_},
          {"comparison", comparison_},
          {"edits", edits_},
          {"edit_count", edit_count_},
          {"can_undo", can_undo_},
          {"version", image_.version},
          {"diff_version", diff_.version}};
}

Picture Session::image() const {
  std::lock_guard<std::mutex> lock(published_);
  return image_;
}

Picture Session::diff() const {
  std::lock_guard<std::mutex> lock(published_);
  return diff_;
}

std::string Session::protocol_json() const {
  std::lock_guard<std::mutex> lock(published_);
  if (!source_.protocol_problem.empty()) refuse(source_.protocol_problem);
  json p = protocol_for(settings_, steps_);
  p["out"] = "session";
  return p.dump(2) + "\n";
}

}  // namespace vplane::viewer
