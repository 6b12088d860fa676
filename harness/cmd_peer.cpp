// vplane peer: VTK 9's CPU ray caster (vtkFixedPointVolumeRayCastMapper,
// Debian python3-vtk9, under xvfb-run) side by side with our renderers on
// the same scene. A Python worker (harness/peer_vtk.py) renders on request
// through a pipe, one JSON line per request and reply; our renderers are
// timed in this process with the same calls as `vplane protocol`, the
// methods interleaved run by run. What the worker is given, and why, is in
// shared/design/PEERS.md's list of pitfalls: a mirror in x, a headlight
// with white ambient, voxel centres at half a spacing, the sample distance
// and the opacity unit distance in world units, one window for the run.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <sstream>

#include <OpenImageIO/imageio.h>
#include <nlohmann/json.hpp>
#include <tbb/global_control.h>

#include "datasets/atomic_file.h"
#include "datasets/error.h"
#include "datasets/phantom.h"
#include "datasets/transfer_function.h"
#include "datasets/volume_io.h"
#include "engine/threads.h"
#include "harness/commands.h"
#include "harness/image_io.h"
#include "harness/interrupt.h"
#include "harness/options.h"
#include "harness/protocol.h"
#include "harness/run_info.h"
#include "harness/scene_setup.h"

extern char** environ;

#ifndef VPLANE_PEER_SCRIPT
#define VPLANE_PEER_SCRIPT "harness/peer_vtk.py"
#endif

namespace vplane::harness {

namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using clock_type = std::chrono::steady_clock;

double since(clock_type::time_point t0) { return std::chrono::duration<double>(clock_type::now() - t0).count(); }
std::string fmt(double v, int digits = 4) { return std::isfinite(v) ? format_number(v, digits) : std::string(); }

// ---- The worker ------------------------------------------------------------

// Runs argv with stdout and stderr sent to /dev/null; true if it exits 0.
bool runs_ok(const std::vector<std::string>& argv) {
  std::vector<char*> a;
  for (const auto& s : argv) a.push_back(const_cast<char*>(s.c_str()));
  a.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", O_WRONLY, 0);
  pid_t pid = -1;
  const int rc = posix_spawnp(&pid, a[0], &fa, nullptr, a.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  if (rc != 0) return false;
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  return WIFEXITED(status) && WEXITSTATUS(status) == 0;
}

bool on_path(const std::string& name) {
  const char* path = std::getenv("PATH");
  std::istringstream in(path ? path : "/usr/bin:/bin");
  for (std::string dir; std::getline(in, dir, ':');)
    if (!dir.empty() && ::access((fs::path(dir) / name).c_str(), X_OK) == 0) return true;
  return false;
}

// harness/peer_vtk.py under xvfb-run, stdin and stdout piped, stderr ours.
class Worker {
 public:
  Worker(const std::string& python, const std::string& script) {
    int in[2], out[2];
    if (::pipe(in) != 0 || ::pipe(out) != 0) throw std::runtime_error("peer: cannot create pipes");
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, in[0], 0);
    posix_spawn_file_actions_adddup2(&fa, out[1], 1);
    for (int fd : {in[0], in[1], out[0], out[1]}) posix_spawn_file_actions_addclose(&fa, fd);
    std::vector<std::string> argv{"xvfb-run", "-a", python, script};
    // Our threads are pinned one per CPU (engine/threads.h), and a child
    // inherits the spawning thread's single CPU: VTK gets every CPU back.
    if (const std::string cpus = engine::cpus_before_pinning(); !cpus.empty())
      argv.insert(argv.begin(), {"taskset", "-c", cpus});
    std::vector<char*> a;
    for (auto& s : argv) a.push_back(s.data());
    a.push_back(nullptr);
    const int rc = posix_spawnp(&pid_, a[0], &fa, nullptr, a.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    ::close(in[0]);
    ::close(out[1]);
    to_ = in[1];
    from_ = out[0];
    if (rc != 0) {
      pid_ = -1;
      throw std::runtime_error("peer: cannot start " + argv[0] + ": " + std::strerror(rc));
    }
  }
  Worker(const Worker&) = delete;
  Worker& operator=(const Worker&) = delete;
  // The worker ends at the end of its input; its stdout is closed only
  // once it has gone, so that it never writes into a closed pipe.
  ~Worker() {
    if (to_ >= 0) ::close(to_);
    if (pid_ > 0) {
      int status = 0;
      while (waitpid(pid_, &status, 0) < 0 && errno == EINTR) {
      }
    }
    if (from_ >= 0) ::close(from_);
  }

  // One request, one reply; a failure reply or a dead worker throws.
  json call(const json& request, double timeout_s = 600.0) {
    const std::string line = request.dump() + "\n";
    for (std::size_t done = 0; done < line.size();) {
      const ssize_t n = ::write(to_, line.data() + done, line.size() - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) throw std::runtime_error("peer: the VTK worker is gone (see its messages above)");
      done += static_cast<std::size_t>(n);
    }
    const auto t0 = clock_type::now();
    for (;;) {
      const auto nl = buf_.find('\n');
      if (nl != std::string::npos) {
        const std::string reply = buf_.substr(0, nl);
        buf_.erase(0, nl + 1);
        json r;
        try {
          r = json::parse(reply);
        } catch (const std::exception&) {
          throw std::runtime_error("peer: the VTK worker replied something that is not JSON: " + reply.substr(0, 200));
        }
        if (!r.value("ok", false))
          throw std::runtime_error("peer: VTK worker: " + r.value("error", std::string("failed")));
        return r;
      }
      const double left = timeout_s - since(t0);
      if (left <= 0) throw std::runtime_error("peer: the VTK worker did not answer within " + fmt(timeout_s) + " s");
      pollfd p{from_, POLLIN, 0};
      const int ready = ::poll(&p, 1, static_cast<int>(std::min(left, 1.0) * 1000) + 1);
      if (ready < 0 && errno != EINTR) throw std::runtime_error("peer: poll failed");
      if (interrupted()) throw std::runtime_error(std::string("peer: interrupted by ") + interrupt_name());
      if (ready <= 0) continue;
      char chunk[4096];
      const ssize_t n = ::read(from_, chunk, sizeof chunk);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) throw std::runtime_error("peer: the VTK worker ended (see its messages above)");
      buf_.append(chunk, static_cast<std::size_t>(n));
    }
  }

 private:
  pid_t pid_ = -1;
  int to_ = -1, from_ = -1;
  std::string buf_;
};

// A temporary directory, removed with everything in it.
struct TempDir {
  fs::path path;
  TempDir() {
    const char* t = std::getenv("TMPDIR");
    std::string tmpl = (fs::path(t && *t ? t : "/tmp") / "vplane_peer.XXXXXX").string();
    if (!::mkdtemp(tmpl.data())) throw std::runtime_error("peer: cannot create a temporary directory");
    path = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

// ---- Transfer functions for VTK --------------------------------------------

using Ramp = std::vector<glm::vec2>;

// O' = min(1, f O) on a ramp, with a point where f O crosses 1 between two
// ramp points, so that the piecewise-linear function is the edited one.
Ramp scale_ramp(const Ramp& r, double f) {
  Ramp out;
  for (std::size_t i = 0; i < r.size(); ++i) {
    if (i > 0) {
      const double a = f * r[i - 1].y, b = f * r[i].y;
      if ((a < 1.0) != (b < 1.0) && a != b) {
        const double t = (1.0 - a) / (b - a);
        out.push_back({static_cast<float>(r[i - 1].x + t * (r[i].x - r[i - 1].x)), 1.0f});
      }
    }
    out.push_back({r[i].x, static_cast<float>(std::min(1.0, f * r[i].y))});
  }
  return out;
}

// The classes with the factors of `edits` applied to every sample of the
// classes they select (what a transfer-function change does everywhere).
json tf_for_vtk(const datasets::TransferFunction& tf, const std::vector<engine::OpacityEdit>& edits) {
  json classes = json::array();
  for (int c = 0; c < tf.class_count(); ++c) {
    const datasets::MaterialClass& m = tf.at(c);
    Ramp r = m.opacity;
    for (const auto& e : edits)
      if (e.classes.none() || e.classes.test(static_cast<std::size_t>(c))) r = scale_ramp(r, e.factor);
    json pts = json::array();
    for (const auto& p : r) pts.push_back({p.x, p.y});
    classes.push_back({{"lo", m.lo}, {"hi", m.hi}, {"colour", {m.colour.r, m.colour.g, m.colour.b}}, {"opacity", pts}});
  }
  return classes;
}

// ---- Images ----------------------------------------------------------------

using Rgb8 = std::vector<std::uint8_t>;  // width x height x 3, row 0 at the top

// Our premultiplied RGBA over black, 8 bits.
Rgb8 to_rgb8(const std::vector<glm::vec4>& img) {
  Rgb8 out(img.size() * 3);
  for (std::size_t i = 0; i < img.size(); ++i)
    for (int c = 0; c < 3; ++c) {
      const float v = img[i][c];
      out[i * 3 + c] = static_cast<std::uint8_t>(std::lround(std::isfinite(v) ? std::clamp(v, 0.0f, 1.0f) * 255.0f : 0.0f));
    }
  return out;
}

// VTK's PNG as vplane sees the scene: mirrored back in x.
Rgb8 read_vtk_png(const std::string& path, int w, int h) {
  auto in = OIIO::ImageInput::open(path);
  if (!in) throw std::runtime_error("peer: cannot read VTK's image " + path + ": " + OIIO::geterror());
  const OIIO::ImageSpec& s = in->spec();
  if (s.width != w || s.height != h || s.nchannels < 3)
    throw std::runtime_error("peer: VTK's image is " + std::to_string(s.width) + "x" + std::to_string(s.height) + "x" +
                             std::to_string(s.nchannels) + ", not " + std::to_string(w) + "x" + std::to_string(h) + " RGB");
  std::vector<std::uint8_t> px(static_cast<std::size_t>(w) * h * s.nchannels);
  if (!in->read_image(0, 0, 0, s.nchannels, OIIO::TypeDesc::UINT8, px.data()))
    throw std::runtime_error("peer: cannot read VTK's image " + path + ": " + in->geterror());
  in->close();
  Rgb8 out(static_cast<std::size_t>(w) * h * 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c)
        out[(static_cast<std::size_t>(y) * w + x) * 3 + c] =
            px[(static_cast<std::size_t>(y) * w + (w - 1 - x)) * s.nchannels + c];
  return out;
}

// Root mean square difference over the RGB channels, in [0, 1].
double rmse8(const Rgb8& a, const Rgb8& b) {
  double s = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const double d = (double(a[i]) - double(b[i])) / 255.0;
    s += d * d;
  }
  return a.empty() ? 0.0 : std::sqrt(s / double(a.size()));
}

// ours | VTK | |difference| x 8, each w x h.
std::vector<glm::vec4> side_by_side(const Rgb8& ours, const Rgb8& vtk, int w, int h) {
  std::vector<glm::vec4> out(static_cast<std::size_t>(3 * w) * h, glm::vec4(0, 0, 0, 1));
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const std::size_t i = (static_cast<std::size_t>(y) * w + x) * 3;
      glm::vec4 a(0, 0, 0, 1), b(0, 0, 0, 1), d(0, 0, 0, 1);
      for (int c = 0; c < 3; ++c) {
        a[c] = ours[i + c] / 255.0f;
        b[c] = vtk[i + c] / 255.0f;
        d[c] = std::min(1.0f, 8.0f * std::abs(a[c] - b[c]));
      }
      const std::size_t row = static_cast<std::size_t>(y) * 3 * w;
      out[row + x] = a;
      out[row + w + x] = b;
      out[row + 2 * w + x] = d;
    }
  return out;
}

// ---- The run ---------------------------------------------------------------

// Before every timed call, either side's: a short untimed pause, so that the
// other side's worker threads, which spin for a while after their work (TBB's
// do), do not compete with it for the two cores.
void settle() { ::usleep(20000); }

struct Row {
  std::string termination;  // "1e-4", "vtk"
  double t_stop = 0.0;
  std::string step;   // initial-cold, initial, unchanged, reduction, intensification
  std::string scope;  // "everywhere" (as a TF change) or "region" (Table I's)
  std::string method;
  std::vector<double> seconds;
  double rmse = std::numeric_limits<double>::quiet_NaN();
  std::string versus;
  std::uint64_t samples = 0;
  double median() const { return seconds.empty() ? std::numeric_limits<double>::quiet_NaN() : harness::median(seconds); }
  double min() const { return seconds.empty() ? 0.0 : *std::min_element(seconds.begin(), seconds.end()); }
  double max() const { return seconds.empty() ? 0.0 : *std::max_element(seconds.begin(), seconds.end()); }
};

struct Picture {
  std::string name;
  std::vector<glm::vec4> rgba;
  int width = 0, height = 0;
};

std::string term_label(double t) { return t == vtk_termination ? "vtk" : format_number(t, 6); }

// Edits for a volume file without a protocol: every class but the last
// (highest values) off in the middle third of the rows; the last class x 3
// in the centre quarter of the image. One class: it is halved, then x 3.
std::vector<ProtocolStep> generic_edits(const datasets::TransferFunction& tf, int w, int h) {
  ProtocolStep r, i;
  r.name = "reduction";
  r.op = "reduce";
  r.region = std::array<int, 4>{0, h / 3, w, std::max(h / 3 + 1, 2 * h / 3)};
  r.factor = tf.class_count() > 1 ? 0.0 : 0.5;
  for (int c = 0; c + 1 < tf.class_count(); ++c) r.classes.push_back(tf.at(c).name);
  if (r.classes.empty()) r.classes.push_back(tf.at(0).name);
  i.name = "intensification";
  i.op = "intensify";
  i.classes = {tf.at(tf.class_count() - 1).name};
  i.region = std::array<int, 4>{w / 4, h / 4, std::max(w / 4 + 1, 3 * w / 4), std::max(h / 4 + 1, 3 * h / 4)};
  i.factor = 3.0;
  return {r, i};
}

}  // namespace

int cmd_peer(Args& args) {
  args.accept({"volume", "tf", "grid", "scale", "protocol", "runs", "warmup", "out", "threads", "termination", "methods",
               "python", "script", "rate", "layout", "policy", "path", "sb-samples"},
              {"no-shading", "no-images"});
  if (args.help()) {
    std::printf(
        "usage: vplane peer [[--volume] FILE [--tf TF.json] [--protocol P.json] | --scale S]\n"
        "                   [--runs N] [--warmup W] [--termination T|vtk] [--threads N]\n"
        "                   [--methods exact,vp[,sb,sb-array]] [--out DIR] [--no-images] [--no-shading]\n"
        "                   [--python PYTHON] [--script peer_vtk.py] [--rate K] [--layout L] [--policy P]\n\n"
        "VTK 9's CPU ray caster (vtkFixedPointVolumeRayCastMapper, Debian python3-vtk9, under\n"
        "xvfb-run from Debian xvfb) beside our renderers on the same scene: the sloth phantom at\n"
        "scale S (default 1) or a volume FILE with its transfer function; ortho-z (parallel rays\n"
        "along z, one pixel per voxel column), one-voxel step, shaded, N threads (default 2) for both.\n"
        "Steps: the first render (VTK cold, computing its normals, and warm), a re-render with\n"
        "nothing changed, and Table I's reduction and intensification (the sloth's regions; for a\n"
        "FILE, those of --protocol or a generic pair). VTK can only change its transfer function\n"
        "everywhere, so each edit is timed as that change (VTK, exact, vp on the whole image) and\n"
        "in Table I's region (exact, vp). Medians of N runs (default 5) after W warm-up runs\n"
        "(default 1), VTK and our methods interleaved. Runs at our default termination 1e-4 and at\n"
        "VTK's fixed 255/32767 (--termination picks one; VTK's own cannot be changed). Images are\n"
        "compared with our exact one (rmse on 8-bit RGB over black). Writes DIR/peer.csv,\n"
        "DIR/peer.md and DIR/*.png (ours | VTK | difference x 8); DIR default results/peer.\n"
        "--python: the interpreter with VTK (default /usr/bin/python3).\n");
    return 0;
  }
  const std::string& cmd = args.command();
  // Everything about the input first: bad input fails without VTK.
  std::string file;
  if (auto v = args.get("volume")) file = *v;
  if (args.positional().size() > (args.get("volume") ? 0u : 1u))
    throw datasets::InputError(cmd, "expects at most one volume file");
  if (file.empty() && args.positional().size() == 1) file = args.positional()[0];
  if (!file.empty() && args.get("scale")) throw datasets::InputError(cmd, "--scale is the sloth phantom's, not a file's");
  if (file.empty() && (args.get("tf") || args.get("protocol") || args.get("grid")))
    throw datasets::InputError(cmd, "--tf, --grid and --protocol go with a volume file");
  const int scale = static_cast<int>(args.get_int("scale", 1, 1, 8));
  const int runs = static_cast<int>(args.get_int("runs", 5, 1, 1000));
  const int warmup = static_cast<int>(args.get_int("warmup", 1, 0, 100));
  const int threads = static_cast<int>(args.get_int("threads", 2, 1, 256));
  std::vector<double> thresholds{1e-4, vtk_termination};
  if (auto t = args.get("termination")) thresholds = {parse_termination(*t, cmd)};
  std::vector<engine::Method> methods;
  {
    std::istringstream in(args.get_or("methods", "exact,vp"));
    for (std::string n; std::getline(in, n, ',');) {
      const auto m = engine::method_from_name(n);
      if (!m || engine::is_splat(*m)) throw datasets::InputError(cmd, "--methods: unknown ray-casting method '" + n + "'");
      if (std::find(methods.begin(), methods.end(), *m) != methods.end())
        throw datasets::InputError(cmd, "--methods: '" + n + "' twice");
      methods.push_back(*m);
    }
    if (std::find(methods.begin(), methods.end(), engine::Method::exact) == methods.end())
      throw datasets::InputError(cmd, "--methods must include exact (every image is compared with it)");
  }
  engine::RendererOptions ro;
  ro.plane = plane_config_from(args);
  ro.sb_samples = parse_keep(args.get_or("sb-samples", "all"), cmd + " --sb-samples");
  engine::SceneOptions so;
  so.shading.enabled = !args.flag("no-shading");
  const std::string out = args.get("out") ? *args.get("out") : (fs::path(results_dir("")) / "peer").string();
  {
    const fs::path parent = fs::absolute(out).parent_path();
    std::error_code ec;
    if (!fs::is_directory(parent, ec)) throw datasets::InputError(out, "its parent directory does not exist");
    if (fs::exists(out, ec) && !fs::is_directory(out, ec)) throw datasets::InputError(out, "is not a directory");
  }
  std::optional<Protocol> protocol;
  if (auto p = args.get("protocol")) protocol = load_protocol(*p);
  const std::string python = args.get_or("python", "/usr/bin/python3");
  std::string script = args.get_or("script", "");
  if (script.empty()) {
    const char* root = std::getenv("VPLANE_ROOT");
    script = root && *root && fs::exists(fs::path(root) / "harness/peer_vtk.py")
                 ? (fs::path(root) / "harness/peer_vtk.py").string()
                 : std::string(VPLANE_PEER_SCRIPT);
  }
  if (!fs::is_regular_file(script)) throw datasets::InputError(script, "the VTK worker script is not there");

  // VTK: present, or one line saying what is missing; after the options
  // and the volume file's existence, so that those fail without VTK.
  if (!file.empty()) {
    std::error_code ec;
    if (!fs::exists(file, ec)) throw datasets::InputError(file, "no such file");
    datasets::precheck_volume(file);
  }
  if (!runs_ok({python, "-c", "import vtk, numpy"}))
    throw datasets::InputError(cmd, python + " cannot import vtk and numpy (Debian python3-vtk9; harness/run peer installs it)");
  if (!on_path("xvfb-run"))
    throw datasets::InputError(cmd, "xvfb-run is not installed (Debian xvfb; harness/run peer installs it)");

  // The volume and transfer function.
  std::shared_ptr<const datasets::Volume> vol;
  std::string volume_name, tag;
  datasets::TransferFunction tf = datasets::TransferFunction::sloth_default();
  if (file.empty()) {
    datasets::PhantomOptions po;
    po.kind = datasets::PhantomKind::sloth;
    po.scale = scale;
    po.seed = 1;
    po.labels = false;
    std::fprintf(stderr, "peer: making the sloth phantom at scale %d\n", scale);
    vol = std::make_shared<const datasets::Volume>(datasets::make_phantom(po).volume);
    volume_name = "the sloth phantom, scale " + std::to_string(scale) + ", seed 1";
    tag = "sloth" + (scale != 1 ? std::to_string(scale) : std::string());
  } else {
    if (auto t = args.get("tf")) tf = datasets::TransferFunction::load(*t);
    vol = std::make_shared<const datasets::Volume>(datasets::read_volume(file, {}, args.get_or("grid", "density")));
    volume_name = file;
    tag = fs::path(file).stem().string();
    if (tag.empty()) tag = "volume";
  }
  const datasets::Dims dims = vol->dims();
  const glm::dvec3 sp = vol->spacing();
  if (sp.x != sp.y)
    throw datasets::InputError(volume_name, "the peer run needs equal x and y spacing (one square pixel per voxel column), not " +
                                                format_number(sp.x) + " and " + format_number(sp.y));

  // The scenes, one per threshold, and the edits checked against them.
  struct Setup {
    double t_stop;
    SceneSetup s;
    std::vector<ProtocolStep> steps;
    std::vector<engine::OpacityEdit> region, everywhere;
  };
  std::vector<Setup> setups;
  Protocol p;
  if (protocol) {
    p = *protocol;
    p.steps.clear();
    for (const auto& s : protocol->steps)
      if (s.op == "reduce" || s.op == "intensify") p.steps.push_back(s);
    if (p.steps.empty()) throw datasets::InputError(protocol->path, "has no reduce or intensify step for the peer run");
  } else if (file.empty()) {
    p = table1_protocol(scale, runs, ro.plane, ro.sb_samples);
    std::vector<ProtocolStep> edits;
    for (const auto& s : p.steps)
      if (s.op == "reduce" || s.op == "intensify") edits.push_back(s);
    p.steps = edits;
  } else {
    p.path = cmd;
  }
  for (double t : thresholds) {
    engine::SceneOptions o = so;
    o.termination = t;
    Setup st{t, make_scene(vol, tf, CameraSpec{}, std::nullopt, o, volume_name), {}, {}, {}};
    const engine::Scene& scene = *st.s.scene;
    if (!protocol && !file.empty()) p.steps = generic_edits(scene.tf(), scene.width(), scene.height());
    st.steps = p.steps;
    Protocol q = p;
    q.steps = st.steps;
    for (const ResolvedStep& r : resolve_steps(q, scene, st.s.state)) {
      st.region.push_back(r.edit);
      engine::OpacityEdit e = r.edit;
      e.region = engine::Region{0, 0, scene.width(), scene.height(), nullptr};
      e.key_lo = 0;
      e.key_hi = UINT32_MAX;
      st.everywhere.push_back(e);
    }
    for (engine::Method m : methods) check_memory(scene, m, ro.plane, ro.sb_samples, volume_name);
    setups.push_back(std::move(st));
  }
  const engine::Scene& scene0 = *setups[0].s.scene;
  const int w = scene0.width(), h = scene0.height();
  const double voxel = scene0.camera().voxel();


  ::signal(SIGPIPE, SIG_IGN);
  tbb::global_control limit(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(threads));
  const RunInfo info = run_info();
  TempDir tmp;
  const std::string raw = (tmp.path / "volume.f32").string();
  {
    std::ofstream f(raw, std::ios::binary);
    f.write(reinterpret_cast<const char*>(vol->data().data()), static_cast<std::streamsize>(vol->size() * sizeof(float)));
    if (!f) throw std::runtime_error("peer: cannot write " + raw);
  }
  const auto t_start = clock_type::now();
  std::fprintf(stderr, "peer: %s (%s), %dx%d ortho-z, %d threads; starting VTK\n", volume_name.c_str(),
               datasets::to_string(dims).c_str(), w, h, threads);
  Worker vtk(python, script);
  const engine::ShadingOptions& sh = scene0.options().shading;
  const json loaded = vtk.call({{"cmd", "load"},
                                {"raw", raw},
                                {"dims", {dims.x, dims.y, dims.z}},
                                {"spacing", {sp.x, sp.y, sp.z}},
                                {"threads", threads},
                                {"sample_distance", scene0.step_world()},
                                {"unit_distance", tf.unit_distance() * voxel},
                                {"shading",
                                 {{"enabled", sh.enabled},
                                  {"ambient", sh.ambient},
                                  {"diffuse", sh.diffuse},
                                  {"specular", sh.specular},
                                  {"shininess", sh.shininess}}},
                                {"tf", tf_for_vtk(tf, {})}});
  const std::string vtk_version = loaded.value("vtk", std::string("?"));
  const double vtk_first = loaded.value("first_seconds", 0.0);
  std::fprintf(stderr, "peer: VTK %s loaded; its very first render took %.3f s\n", vtk_version.c_str(), vtk_first);

  std::vector<Row> rows;
  std::vector<Picture> pictures;
  int vtk_images = 0;
  // VTK renders; the image of the last timed run is read back.
  auto vtk_render = [&](const json& tf_json, bool cold, bool keep, Rgb8* image) {
    settle();
    json req{{"cmd", "render"}, {"cold", cold}, {"tf", tf_json}};
    std::string png;
    if (keep) {
      png = (tmp.path / ("vtk" + std::to_string(vtk_images++) + ".png")).string();
      req["out"] = png;
    }
    const double s = vtk.call(req).value("seconds", 0.0);
    if (keep && image) *image = read_vtk_png(png, w, h);
    return s;
  };
  auto progress = [&](const Row& r) {
    std::fprintf(stderr, "peer: [%6.1f s] T %-6s %-16s %-10s %-6s median %.4f s%s\n", since(t_start),
                 r.termination.c_str(), r.step.c_str(), r.scope.c_str(), r.method.c_str(), r.median(),
                 std::isfinite(r.rmse) ? (", rmse " + fmt(r.rmse, 3)).c_str() : "");
  };

  for (const Setup& st : setups) {
    const engine::Scene& scene = *st.s.scene;
    const std::string tl = term_label(st.t_stop);
    auto row = [&](const std::string& step, const std::string& scope, const std::string& method) {
      Row r;
      r.termination = tl;
      r.t_stop = st.t_stop;
      r.step = step;
      r.scope = scope;
      r.method = method;
      return r;
    };
    const std::size_t nm = methods.size();
    const std::size_t exact_i = static_cast<std::size_t>(std::find(methods.begin(), methods.end(), engine::Method::exact) - methods.begin());
    // Our rows of one step: times, then images against exact's.
    auto finish = [&](const std::string& step, const std::string& scope, std::vector<Row>& ours,
                      const std::vector<std::unique_ptr<engine::Renderer>>& current, Row* vtk_row, const Rgb8* vtk_img) {
      const Rgb8 truth = to_rgb8(current[exact_i]->image());
      for (std::size_t m = 0; m < nm; ++m) {
        ours[m].rmse = rmse8(to_rgb8(current[m]->image()), truth);
        ours[m].versus = "exact, same step";
      }
      if (vtk_row) {
        vtk_row->rmse = rmse8(*vtk_img, truth);
        vtk_row->versus = scope == "everywhere" ? "exact, same change everywhere" : "exact, same step";
        pictures.push_back({tag + "-t" + tl + "-" + step + ".png", side_by_side(truth, *vtk_img, w, h), 3 * w, h});
      }
    };

    // (1) First render: VTK cold (normals recomputed) and warm; ours from a
    // new renderer.
    std::vector<std::unique_ptr<engine::Renderer>> current(nm);
    {
      Row cold = row("initial-cold", "", "vtk"), warm = row("initial", "", "vtk");
      std::vector<Row> ours;
      for (auto m : methods) ours.push_back(row("initial", "", std::string(engine::method_name(m))));
      Rgb8 img;
      const json base_tf = tf_for_vtk(tf, {});
      for (int i = -warmup; i < runs && !interrupted(); ++i) {
        const bool last = i + 1 == runs;
        const double c = vtk_render(base_tf, true, false, nullptr);
        const double t = vtk_render(nullptr, false, last, &img);
        if (i >= 0) cold.seconds.push_back(c), warm.seconds.push_back(t);
        for (std::size_t m = 0; m < nm && !interrupted(); ++m) {
          auto r = engine::make_renderer(methods[m], scene, st.s.state, ro);
          engine::Counters cn;
          settle();
          const auto t0 = clock_type::now();
          r->render(cn);
          const double s = since(t0);
          if (i < 0) continue;
          ours[m].seconds.push_back(s);
          ours[m].samples = cn.samples;
          if (last) current[m] = std::move(r);
        }
      }
      if (interrupted()) break;
      finish("initial", "", ours, current, &warm, &img);
      cold.rmse = warm.rmse;
      cold.versus = warm.versus;
      for (Row* r : {&cold, &warm}) progress(*r), rows.push_back(*r);
      for (auto& r : ours) progress(r), rows.push_back(r);
    }
    // (2) Nothing changed: VTK renders again; ours re-render the same object.
    {
      Row v = row("unchanged", "", "vtk");
      std::vector<Row> ours;
      for (auto m : methods) ours.push_back(row("unchanged", "", std::string(engine::method_name(m))));
      Rgb8 img;
      for (int i = -warmup; i < runs && !interrupted(); ++i) {
        const double t = vtk_render(nullptr, false, i + 1 == runs, &img);
        if (i >= 0) v.seconds.push_back(t);
        for (std::size_t m = 0; m < nm && !interrupted(); ++m) {
          engine::Counters cn;
          settle();
          const auto t0 = clock_type::now();
          current[m]->render(cn);
          const double s = since(t0);
          if (i < 0) continue;
          ours[m].seconds.push_back(s);
          ours[m].samples = cn.samples;
        }
      }
      if (interrupted()) break;
      finish("unchanged", "", ours, current, &v, &img);
      progress(v), rows.push_back(v);
      for (auto& r : ours) progress(r), rows.push_back(r);
    }
    // (3) The edits, cumulative: everywhere (VTK's transfer-function change,
    // and ours on the whole image) and in Table I's region (ours only).
    std::vector<std::unique_ptr<engine::Renderer>> everywhere(nm), region(nm);
    for (std::size_t m = 0; m < nm; ++m) everywhere[m] = current[m]->clone(), region[m] = current[m]->clone();
    for (std::size_t k = 0; k < st.steps.size() && !interrupted(); ++k) {
      const std::string step = st.steps[k].name;
      const json edited_tf = tf_for_vtk(tf, std::vector<engine::OpacityEdit>(st.everywhere.begin(), st.everywhere.begin() + k + 1));
      Row v = row(step, "everywhere", "vtk");
      std::vector<Row> ours_e, ours_r;
      for (auto m : methods) {
        ours_e.push_back(row(step, "everywhere", std::string(engine::method_name(m))));
        ours_r.push_back(row(step, "region", std::string(engine::method_name(m))));
      }
      std::vector<std::unique_ptr<engine::Renderer>> next_e(nm), next_r(nm);
      Rgb8 img;
      for (int i = -warmup; i < runs && !interrupted(); ++i) {
        const bool last = i + 1 == runs;
        const double t = vtk_render(edited_tf, false, last, &img);
        if (i >= 0) v.seconds.push_back(t);
        for (std::size_t m = 0; m < nm && !interrupted(); ++m)
          for (int scope = 0; scope < 2; ++scope) {
            auto r = (scope == 0 ? everywhere : region)[m]->clone();
            engine::Counters cn;
            settle();
            const auto t0 = clock_type::now();
            r->edit(scope == 0 ? st.everywhere[k] : st.region[k], cn);
            const double s = since(t0);
            if (i < 0) continue;
            Row& out_row = (scope == 0 ? ours_e : ours_r)[m];
            out_row.seconds.push_back(s);
            out_row.samples = cn.samples;
            if (last) (scope == 0 ? next_e : next_r)[m] = std::move(r);
          }
      }
      if (interrupted()) break;
      finish(step, "everywhere", ours_e, next_e, &v, &img);
      finish(step, "region", ours_r, next_r, nullptr, nullptr);
      progress(v), rows.push_back(v);
      for (auto& r : ours_e) progress(r), rows.push_back(r);
      for (auto& r : ours_r) progress(r), rows.push_back(r);
      everywhere = std::move(next_e);
      region = std::move(next_r);
    }
    if (interrupted()) break;
  }
  if (interrupted()) {
    std::fprintf(stderr, "vplane: peer: interrupted by %s; nothing written\n", interrupt_name());
    return 130;
  }

  // ---- Output ----
  std::ostringstream csv;
  csv << info.csv_comment() << "# vtk: " << vtk_version << " vtkFixedPointVolumeRayCastMapper\n"
      << "# volume: " << volume_name << " " << datasets::to_string(dims) << "\n"
      << "termination,step,scope,method,median_s,min_s,max_s,runs,samples,rmse_rgb8,versus\n";
  for (const Row& r : rows)
    csv << r.termination << "," << r.step << "," << r.scope << "," << r.method << "," << fmt(r.median(), 6) << ","
        << fmt(r.min(), 6) << "," << fmt(r.max(), 6) << "," << r.seconds.size() << "," << (r.method == "vtk" ? std::string() : std::to_string(r.samples))
        << "," << fmt(r.rmse, 5) << "," << r.versus << "\n";

  auto find = [&](const std::string& tl, const std::string& step, const std::string& scope, const std::string& method) -> const Row* {
    for (const Row& r : rows)
      if (r.termination == tl && r.step == step && r.scope == scope && r.method == method) return &r;
    return nullptr;
  };
  std::ostringstream md;
  md << "# Peer comparison: VTK's CPU ray caster beside vplane\n\n"
     << "VTK " << vtk_version << " `vtkFixedPointVolumeRayCastMapper` (Debian python3-vtk9, under `xvfb-run -a`) and "
     << "vplane's renderers on " << volume_name << " (" << datasets::to_string(dims) << ", spacing "
     << format_number(sp.x) << " " << format_number(sp.y) << " " << format_number(sp.z) << "): " << w << " x " << h
     << " parallel rays along z (ortho-z, one per voxel column), one sample per voxel along the ray ("
     << format_number(scene0.step_world()) << " world units, also VTK's sample distance and opacity unit distance), "
     << (sh.enabled ? "shaded (ambient " + format_number(sh.ambient) + ", diffuse " + format_number(sh.diffuse) +
                          ", specular " + format_number(sh.specular) + ", shininess " + format_number(sh.shininess) +
                          "; VTK with a white headlight)"
                    : std::string("unshaded"))
     << ", " << threads << " threads for both. Each number is the median of " << runs << " runs after " << warmup
     << " warm-up, VTK and our methods interleaved run by run, each timed call after a 20 ms pause (so that "
        "the other side's idle threads are not spinning); VTK's time is that of `Render()` in the worker (with "
     << "setting its transfer function when it changes), ours that of the renderer's call. Made by `harness/run peer"
     << (file.empty() ? (scale != 1 ? " --scale " + std::to_string(scale) : std::string()) : " --volume " + file)
     << " --runs " << runs << "`.\n\n"
     << "Rows:\n\n"
     << "* **initial**: the first image. VTK *cold* is a render after its input was marked modified, so that it "
        "computes its quantized normals again (what its first render of a volume costs); VTK *warm* is the next "
        "render, normals kept. Ours: a new renderer's `render()` (it keeps nothing between images). The very first "
        "render of the VTK process, with its pipeline set-up, took "
     << fmt(vtk_first, 3) << " s.\n"
     << "* **unchanged**: a re-render with nothing changed (VTK's `Render()`, our `render()` again).\n"
     << "* **reduction**, **intensification**: Table I's edits, cumulative"
     << (file.empty() ? " (the sloth's regions from its geometry, as `vplane table1`)" : protocol ? " (from " + protocol->path + ")" : " (generic: every class but the last off in the middle third of the rows, then the last class x 3 in the centre quarter)")
     << ". A regional edit cannot be expressed in VTK's transfer function: VTK re-renders the whole image with the "
        "classes' opacity changed *everywhere*, and so do our rows marked *everywhere* (exact re-renders; vp edits "
        "its plane over the whole image). The rows marked *region* are Table I's edits as vplane does them "
        "(exact re-renders, vp edits the region), with no VTK counterpart.\n"
     << "* **rmse**: on 8-bit RGB over black, against our exact image of the same step (for VTK's edits, exact "
        "with the same change everywhere), VTK's image mirrored back in x. Side by side in `" << tag
     << "-tT-STEP.png`: ours (exact) | VTK | difference x 8.\n"
     << "* **termination**: ours stops a ray when its transmittance falls below T. VTK's fixed-point mapper stops "
        "when the remaining opacity falls below 0xff / 0x7fff = 255/32767 = "
     << format_number(vtk_termination, 4)
     << " and cannot be changed: only our threshold changes between the two tables; *T = vtk* is ours at VTK's.\n";
  if (tf.unit_distance() != 1.0)
    md << "* The transfer function's unit distance is " << tf.unit_distance()
       << " voxels: VTK scales the opacity before its correction for the step, ours after, so edits differ slightly.\n";
  for (const Setup& st : setups) {
    const std::string tl = term_label(st.t_stop);
    md << "\n## Our termination T = " << (tl == "vtk" ? "255/32767 (VTK's)" : tl) << "\n\n"
       << "| step | VTK s | exact s | vp s |";
    for (auto m : methods)
      if (m != engine::Method::exact && m != engine::Method::vp) md << " " << engine::method_name(m) << " s |";
    md << " exact / VTK | VTK / vp | rmse VTK | rmse vp |\n|---|---:|---:|---:|";
    for (auto m : methods)
      if (m != engine::Method::exact && m != engine::Method::vp) md << "---:|";
    md << "---:|---:|---:|---:|\n";
    std::vector<std::pair<std::string, std::string>> lines{{"initial", ""}, {"unchanged", ""}};
    for (const auto& s : st.steps) lines.push_back({s.name, "everywhere"}), lines.push_back({s.name, "region"});
    for (const auto& [step, scope] : lines) {
      const Row* v = find(tl, step, scope, "vtk");
      if (step == "initial") v = find(tl, "initial", "", "vtk");
      const Row* e = find(tl, step, scope, "exact");
      const Row* vp = find(tl, step, scope, "vp");
      auto cell = [](const Row* r) { return r ? fmt(r->median()) : std::string("-"); };
      std::string label = step + (scope.empty() ? "" : ", " + scope);
      if (step == "initial") {
        const Row* c = find(tl, "initial-cold", "", "vtk");
        md << "| initial, VTK cold | " << cell(c) << " | " << cell(e) << " | " << cell(vp) << " |";
        for (auto m : methods)
          if (m != engine::Method::exact && m != engine::Method::vp) md << " " << cell(find(tl, step, scope, std::string(engine::method_name(m)))) << " |";
        md << " " << (c && e ? fmt(e->median() / c->median(), 3) : "") << " | " << (c && vp ? fmt(c->median() / vp->median(), 3) : "")
           << " | " << (c ? fmt(c->rmse, 3) : "") << " | " << (vp ? fmt(vp->rmse, 3) : "") << " |\n";
        label = "initial, VTK warm";
      }
      md << "| " << label << " | " << cell(v) << " | " << cell(e) << " | " << cell(vp) << " |";
      for (auto m : methods)
        if (m != engine::Method::exact && m != engine::Method::vp) md << " " << cell(find(tl, step, scope, std::string(engine::method_name(m)))) << " |";
      md << " " << (v && e ? fmt(e->median() / v->median(), 3) : "") << " | " << (v && vp ? fmt(v->median() / vp->median(), 3) : "")
         << " | " << (v ? fmt(v->rmse, 3) : "") << " | " << (vp ? fmt(vp->rmse, 3) : "") << " |\n";
    }
  }
  md << "\nFor the region rows, VTK / vp divides VTK's whole-image change by vp's regional edit: what a user of each "
        "waits for after asking for that edit.\n\n"
     << info.markdown_line();

  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec || !fs::is_directory(out)) throw datasets::InputError(out, "cannot create the output directory");
  if (!args.flag("no-images"))
    for (const Picture& pic : pictures) write_image((fs::path(out) / pic.name).string(), pic.width, pic.height, pic.rgba);
  datasets::write_file_atomically((fs::path(out) / "peer.csv").string(), [&](std::ostream& o) { o << csv.str(); });
  datasets::write_file_atomically((fs::path(out) / "peer.md").string(), [&](std::ostream& o) { o << md.str(); });
  std::printf("%s", md.str().c_str());
  std::printf("wrote %s/peer.csv, peer.md%s\n", out.c_str(), args.flag("no-images") ? "" : " and the side-by-side PNGs");
  return 0;
}

}  // namespace vplane::harness
