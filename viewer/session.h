// One viewer session: a volume and transfer function fixed when the server
// starts, a renderer the page configures (method, K, camera), the
// progressive preview running in a worker thread, and the edits applied on
// top, each undoable.
//
// Every request that changes the state is validated as a step of an
// exploration protocol (harness/protocol.h): the same rules and the same
// messages as `vplane protocol`, checked in full before anything changes.
// Requests are serialised (one at a time changes the renderer); one that
// arrives while the preview refines stops the refinement at its next batch
// and then runs. Reading the image or the progress never waits for the
// renderer: the worker publishes a snapshot after every batch.
//
// The session's protocol (protocol_json) replays its edits with `vplane
// protocol`: an initial render of the full data, then every reduction and
// intensification in order. Refinements are left out: they take the preview
// towards the full data that the replay's initial render already samples.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <glm/vec4.hpp>
#include <nlohmann/json.hpp>

#include "datasets/transfer_function.h"
#include "datasets/volume.h"
#include "engine/renderer.h"
#include "engine/scene.h"
#include "octree/pyramid.h"

namespace vplane::viewer {

// What the server was started with; no request can change it (no file name
// ever comes from the page).
struct Source {
  std::shared_ptr<const datasets::Volume> volume;
  datasets::TransferFunction tf;
  std::string name;            // shown on the page
  nlohmann::json volume_json;  // the protocol's "volume": an absolute file name or {"phantom": ...}
  std::optional<std::string> tf_file;  // absolute; none = the sloth's default
  int levels = 3;              // the preview's first image: pyramid level `levels`
  // Why a protocol cannot name this volume (a .vdb grid other than
  // "density"): the session then has no protocol to download.
  std::string protocol_problem;
};

// An image as the page gets it: PNG bytes, RGB over black.
struct Picture {
  std::uint64_t version = 0;
  std::string png;
};

class Session {
 public:
  // Starts with vp, K = 8, ortho-z, and the preview running. Throws
  // datasets::InputError for a volume the viewer cannot show.
  explicit Session(Source source);
  ~Session();
  Session(const Session&) = delete;
  Session& operator=(const Session&) = delete;

  // Each request below takes its body as JSON text and throws
  // datasets::InputError("request", problem) for a bad one, with nothing
  // changed; its answer is a JSON object.

  // {"op": "reduce" | "intensify" | "refine", "classes": [...], "region":
  // [x0, y0, x1, y1], "depth": [d0, d1], "factor": f}: a protocol step.
  nlohmann::json edit(const std::string& body);
  nlohmann::json undo();   // the state before the last edit, bit for bit
  nlohmann::json reset();  // the first image again, edits dropped, preview restarted
  // {"method": "vp" | "sb" | "sb-array" | "exact", "rate": K, "camera": as
  // in a protocol}: any subset; restarts the preview, edits dropped.
  nlohmann::json configure(const std::string& body);
  // The exact renderer on the present state, at the full data: its time,
  // the rmse and largest error of the shown image against it, pixels
  // outside the plane's bound; diff() then shows |shown - exact| x 16.
  nlohmann::json compare();

  // The page's view of everything: size, classes, settings, progress, edits.
  nlohmann::json state() const;
  Picture image() const;
  Picture diff() const;
  std::string protocol_json() const;  // replayable by `vplane protocol`

  // Waits until the preview has stopped (finished or interrupted): tests.
  void wait_idle();

 private:
  struct Settings {
    engine::Method method = engine::Method::vp;
    int rate = 8;
    nlohmann::json rate_json = 8;  // as requested, checked as a protocol's
    nlohmann::json camera = "ortho-z";
  };
  static constexpr long long max_pixels = 2048LL * 2048LL;
  static constexpr std::size_t listed = 50;  // edits the page's state lists
  struct Applied {
    nlohmann::json step;    // as validated, named
    nlohmann::json result;  // what the page showed for it
    std::unique_ptr<engine::Renderer> before;  // for undo
  };

  nlohmann::json protocol_for(const Settings& s, const std::vector<nlohmann::json>& steps) const;
  void start(const Settings& requested);  // new scene and renderer, preview started; throws InputError
  void halt();                    // stops the preview, waits for it
  void publish(const engine::Renderer& r, const nlohmann::json& progress);
  void publish_edits();
  nlohmann::json bound_of(const engine::Renderer& r) const;

  Source source_;
  octree::Pyramid pyramid_;
  // Written under both mutexes (start() holds requests_ and takes
  // published_), so that either one is enough to read them.
  Settings settings_;
  std::unique_ptr<engine::Scene> scene_;
  int width_ = 0, height_ = 0;
  std::unique_ptr<engine::Renderer> renderer_;
  std::vector<Applied> applied_;
  std::size_t next_name_ = 1;

  mutable std::mutex requests_;  // one state-changing request at a time
  std::thread worker_;
  std::atomic<bool> stop_{false};

  mutable std::mutex published_;  // what the readers see
  Picture image_, diff_;
  nlohmann::json progress_ = nlohmann::json::object();
  nlohmann::json last_ = nullptr, comparison_ = nullptr;
  nlohmann::json edits_ = nlohmann::json::array();
  std::vector<nlohmann::json> steps_;  // the protocol's edit steps
  std::size_t edit_count_ = 0;
  bool can_undo_ = false;
  std::uint64_t version_ = 0;
};

}  // namespace vplane::viewer
