// photocharge geometry [--config GRS.toml] --out DIR | --print-default-config
#include <filesystem>
#include <iostream>

#include "cli.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/geometry/grs.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge::cli {

void add_geometry(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("geometry", "Generate a parametric LPF-like sensor: DIR/sensor.toml + DIR/sensor.obj");
  struct Opts {
    std::string config, out, format = "obj";
    bool print_default = false;
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("--config", o->config, "GRS.toml (default: the built-in LPF-like sensor)")->check(CLI::ExistingFile);
  cmd->add_option("--out", o->out, "output folder");
  cmd->add_option("--format", o->format, "mesh format (formats that keep part names): obj | glb | stl")->check(CLI::IsMember({"obj", "glb", "stl"}));
  cmd->add_flag("--print-default-config", o->print_default, "print the full default GRS.toml and exit");
  cmd->callback([o, &run] {
    run = [o]() -> int {
      if (o->print_default) {
        std::cout << io::grs_toml(default_grs_config());
        return 0;
      }
      if (o->out.empty()) throw InputError("geometry: --out DIR is required");
      const std::string mesh_name = "sensor." + o->format;
      const GrsConfig config = o->config.empty() ? default_grs_config() : io::read_grs_config(o->config);
      io::check_output_folder(o->out);
      for (const char* f : {"sensor.toml", mesh_name.c_str()}) io::check_output_target((std::filesystem::path(o->out) / f).string());
      const SensorModel model = build_grs(config);
      throw_if_stopped();
      write_sensor_files(o->out, model, o->format);
      std::cerr << "photocharge: wrote " << o->out << "/sensor.toml and " << mesh_name << " (" << model.surfaces.size()
                << " surfaces, " << model.triangles.size() << " triangles)\n";
      return 0;
    };
  });
}

}  // namespace photocharge::cli
