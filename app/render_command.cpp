// scanpipe render: a point cloud drawn as shaded splats into a PNG. Parsing and printing
// only; the drawing is core/picture.hpp.
#include <fmt/format.h>

#include "app/commands.hpp"
#include "app/options.hpp"
#include "core/error.hpp"
#include "core/io.hpp"
#include "core/outputs.hpp"
#include "core/picture.hpp"

namespace scanpipe::app {
using nlohmann::json;

void add_render(CLI::App& app, Context& ctx) {
  struct Args {
    std::string in, out, color = "shade", against;
    int width = 960, height = 720;
    double splat = 0, error_scale = 0;
  };
  auto a = std::make_shared<Args>();
  auto* sub = app.add_subcommand("render", "Draw a point cloud as shaded splats into a PNG, coloured by shade, normal, quality, view or error");
  sub->add_option("CLOUD", a->in, "The cloud (.ply, .pcd, .xyz, .off)")->required()->check(input_file());
  sub->add_option("-o,--output", a->out, "The picture (.png)")->required();
  sub->add_option("--color", a->color, "shade (gray), normal (RGB of the normal), quality (blue low, red high), view (one colour per view id), "
                                       "error (distance to --against, to its nearest point's tangent plane when it has normals: blue none, red the 99th percentile, as the paper's Fig. 18)")
      ->capture_default_str()->check(CLI::IsMember({"shade", "normal", "quality", "view", "error"}));
  sub->add_option("--against", a->against, "The reference cloud or mesh for --color error")->check(input_file());
  sub->add_option("--width", a->width, "Picture width, pixels")->capture_default_str()->check(number_in(16, 8192));
  sub->add_option("--height", a->height, "Picture height, pixels")->capture_default_str()->check(number_in(16, 8192));
  sub->add_option("--splat", a->splat, "Splat side, pixels (0: from the point spacing)")->capture_default_str()->check(number_in(0, 64));
  sub->add_option("--error-scale", a->error_scale, "The distance drawn red (0: the 99th percentile)")->capture_default_str()->check(number_in(0, 1e9));
  sub->callback([&ctx, a] {
    ctx.check = [a] {
      if (a->color == "error" && a->against.empty()) throw CLI::ValidationError("--color", "error needs --against REFERENCE");
      if (a->color != "error" && !a->against.empty()) throw CLI::ValidationError("--against", "is for --color error only");
    };
    ctx.action = [&ctx, a] {
      std::vector<std::string> inputs{a->in};
      if (!a->against.empty()) inputs.push_back(a->against);
      OutputSet outs(inputs);
      const std::string out = outs.file(a->out);
      report(ctx.progress, "render", 0);
      const PointCloud c = read_cloud(a->in);
      PointCloud reference;
      PictureOptions o;
      o.width = a->width;
      o.height = a->height;
      o.color = picture_color_from_name(a->color);
      o.splat = a->splat;
      o.error_scale = a->error_scale;
      if (!a->against.empty()) {
        reference = read_cloud(a->against);
        o.reference = &reference;
      }
      PictureInfo info;
      try {
        info = write_picture(out, c, o);
      } catch (const Error& e) {
        throw Error(e.file() == out ? a->in : e.file(), e.where(), e.problem());
      }
      outs.commit();
      json j{{"cloud", a->in}, {"output", a->out}, {"color", a->color}, {"points_drawn", info.points_drawn}};
      if (o.color == PictureColor::error) j["error_scale"] = info.error_scale;
      j["summary"] = fmt::format("{} of {} points drawn ({}){} -> {}", info.points_drawn, c.size(), a->color,
                                 o.color == PictureColor::error ? fmt::format(", red at {:.4g}", info.error_scale) : "", a->out);
      return j;
    };
  });
}

}  // namespace scanpipe::app
