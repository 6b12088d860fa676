// Command-line options shared by the rendering commands: camera, sampling
// and virtual-plane settings, each checked with a clear message.
#pragma once

#include <string>
#include <vector>

#include <glm/vec3.hpp>

#include "engine/renderer.h"
#include "engine/scene.h"
#include "engine/virtual_plane.h"
#include "harness/args.h"
#include "harness/scene_setup.h"

namespace vplane::harness {

// The volume file a command was given, by --volume FILE or as its one
// positional argument; empty when neither. More than one is
// InputError(command, expects), the caller's message.
std::string volume_argument(const Args& args, const std::string& expects);

std::vector<std::string> scene_option_names();  // camera, size, view, ... step, termination, brick
std::vector<std::string> plane_option_names();  // rate, layout, policy, path

CameraSpec camera_from(const Args& args);
// VTK's fixed-point ray caster stops a ray when its remaining opacity, in
// 15-bit fixed point (1 = 0x7fff), falls below 0xff: transmittance below
// 255 / 32767 (about 0.00778). `--termination vtk` means this threshold.
inline constexpr double vtk_termination = 255.0 / 32767.0;
// --termination: "vtk" or a number in [0, 0.999999] (0 = never stop).
double parse_termination(const std::string& text, const std::string& where);
engine::SceneOptions scene_options_from(const Args& args);  // also reads the no-shading flag
engine::PlaneConfig plane_config_from(const Args& args);

// "x", "y", "z", optionally ":FACTOR".
CompressSpec parse_compress(const std::string& text, const std::string& where);
// "X,Y,Z" and "WxH".
glm::dvec3 parse_vec3(const std::string& text, const std::string& where, const std::string& what);
void parse_size(const std::string& text, const std::string& where, int& width, int& height);

// Names to enum values, with the message listing the accepted ones.
engine::Layout parse_layout(const std::string& s, const std::string& where);
engine::Policy parse_policy(const std::string& s, const std::string& where);
engine::PathKind parse_path(const std::string& s, const std::string& where);
engine::Keep parse_keep(const std::string& s, const std::string& where);  // all | visible
engine::VpRays parse_vp_rays(const std::string& s, const std::string& where);  // full | threshold | keep

}  // namespace vplane::harness
