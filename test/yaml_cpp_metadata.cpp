// A reader of rosbag2 metadata.yaml that decodes each field with the yaml-cpp calls rosbag2
// Jazzy's reader makes (rosbag2_storage: yaml.hpp and qos.cpp, version 9: QoS policies by
// name), and prints what it read as JSON, for test/test_bag_metadata.py.
//
//   yaml_cpp_metadata BAG/metadata.yaml     the whole document
//   yaml_cpp_metadata --qos FILE            an offered_qos_profiles text (MCAP channel metadata)
//
// Exit status 0 when every field decoded, 1 (with the yaml-cpp error on stderr) otherwise.

#include <cstdint>
#include <cstdio>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "yaml-cpp/yaml.h"

namespace
{

std::string quoted(const std::string & text)
{
  std::ostringstream out;
  out << '"';
  for (unsigned char c : text) {
    switch (c) {
      case '"': out << "\\\""; break;
      case '\\': out << "\\\\"; break;
      case '\n': out << "\\n"; break;
      case '\r': out << "\\r"; break;
      case '\t': out << "\\t"; break;
      default:
        if (c < 0x20) {
          char buffer[8];
          std::snprintf(buffer, sizeof(buffer), "\\u%04x", c);
          out << buffer;
        } else {
          out << c;
        }
    }
  }
  out << '"';
  return out.str();
}

const std::vector<std::string> kHistory{"system_default", "keep_last", "keep_all", "unknown"};
const std::vector<std::string> kPolicy{"system_default", "reliable", "best_effort",
  "transient_local", "volatile", "automatic", "manual_by_topic", "unknown", "best_available"};

std::string policy(const YAML::Node & node, const std::vector<std::string> & names)
{
  const std::string value = node.as<std::string>();
  for (const auto & name : names) {
    if (name == value) {
      return value;
    }
  }
  throw YAML::Exception(node.Mark(), "unknown policy name " + value);
}

std::string rmw_time(const YAML::Node & node)
{
  return "{\"sec\":" + std::to_string(node["sec"].as<uint64_t>()) + ",\"nsec\":" +
         std::to_string(node["nsec"].as<uint64_t>()) + "}";
}

std::string qos_list(const YAML::Node & node)
{
  if (!node.IsSequence()) {
    throw YAML::Exception(node.Mark(), "offered_qos_profiles is not a sequence");
  }
  std::string out = "[";
  for (std::size_t i = 0; i < node.size(); ++i) {
    const YAML::Node q = node[i];
    out += std::string(i ? "," : "") + "{\"history\":" + quoted(policy(q["history"], kHistory)) +
      ",\"depth\":" + std::to_string(q["depth"].as<int>()) +
      ",\"reliability\":" + quoted(policy(q["reliability"], kPolicy)) +
      ",\"durability\":" + quoted(policy(q["durability"], kPolicy)) +
      ",\"deadline\":" + rmw_time(q["deadline"]) +
      ",\"lifespan\":" + rmw_time(q["lifespan"]) +
      ",\"liveliness\":" + quoted(policy(q["liveliness"], kPolicy)) +
      ",\"liveliness_lease_duration\":" + rmw_time(q["liveliness_lease_duration"]) +
      ",\"avoid_ros_namespace_conventions\":" +
      (q["avoid_ros_namespace_conventions"].as<bool>() ? "true" : "false") + "}";
  }
  return out + "]";
}

std::string metadata(const YAML::Node & root)
{
  const YAML::Node info = root["rosbag2_bagfile_information"];
  const int version = info["version"].as<int>();
  std::string out = "{\"version\":" + std::to_string(version) +
    ",\"storage_identifier\":" + quoted(info["storage_identifier"].as<std::string>()) +
    ",\"duration_ns\":" + std::to_string(info["duration"]["nanoseconds"].as<uint64_t>()) +
    ",\"starting_time_ns\":" +
    std::to_string(info["starting_time"]["nanoseconds_since_epoch"].as<uint64_t>()) +
    ",\"message_count\":" + std::to_string(info["message_count"].as<uint64_t>()) +
    ",\"topics\":[";
  const YAML::Node topics = info["topics_with_message_count"];
  if (!topics.IsSequence()) {
    throw YAML::Exception(topics.Mark(), "topics_with_message_count is not a sequence");
  }
  for (std::size_t i = 0; i < topics.size(); ++i) {
    const YAML::Node meta = topics[i]["topic_metadata"];
    out += std::string(i ? "," : "") + "{\"name\":" + quoted(meta["name"].as<std::string>()) +
      ",\"type\":" + quoted(meta["type"].as<std::string>()) +
      ",\"serialization_format\":" + quoted(meta["serialization_format"].as<std::string>()) +
      ",\"offered_qos_profiles\":" + qos_list(meta["offered_qos_profiles"]) +
      ",\"type_description_hash\":" + quoted(meta["type_description_hash"].as<std::string>()) +
      ",\"message_count\":" + std::to_string(topics[i]["message_count"].as<uint64_t>()) + "}";
  }
  out += "],\"relative_file_paths\":[";
  const auto paths = info["relative_file_paths"].as<std::vector<std::string>>();
  for (std::size_t i = 0; i < paths.size(); ++i) {
    out += std::string(i ? "," : "") + quoted(paths[i]);
  }
  out += "],\"compression_format\":" + quoted(info["compression_format"].as<std::string>()) +
    ",\"compression_mode\":" + quoted(info["compression_mode"].as<std::string>()) +
    ",\"files\":[";
  const YAML::Node files = info["files"];
  for (std::size_t i = 0; i < files.size(); ++i) {
    out += std::string(i ? "," : "") + "{\"path\":" + quoted(files[i]["path"].as<std::string>()) +
      ",\"starting_time_ns\":" + std::to_string(
      files[i]["starting_time"]["nanoseconds_since_epoch"].as<uint64_t>()) +
      ",\"duration_ns\":" + std::to_string(files[i]["duration"]["nanoseconds"].as<uint64_t>()) +
      ",\"message_count\":" + std::to_string(files[i]["message_count"].as<uint64_t>()) + "}";
  }
  out += "],\"custom_data\":{";
  const YAML::Node custom = info["custom_data"];
  bool first = true;
  for (YAML::const_iterator it = custom.begin(); it != custom.end(); ++it) {
    out += std::string(first ? "" : ",") + quoted(it->first.as<std::string>()) + ":" +
      quoted(it->second.as<std::string>());
    first = false;
  }
  out += "},\"ros_distro\":" + quoted(info["ros_distro"].as<std::string>()) + "}";
  return out;
}

}  // namespace

int main(int argc, char ** argv)
{
  try {
    if (argc == 3 && std::string(argv[1]) == "--qos") {
      std::cout << qos_list(YAML::LoadFile(argv[2])) << std::endl;
      return 0;
    }
    if (argc != 2) {
      std::cerr << "usage: yaml_cpp_metadata METADATA.yaml | --qos FILE" << std::endl;
      return 2;
    }
    std::cout << metadata(YAML::LoadFile(argv[1])) << std::endl;
  } catch (const YAML::Exception & error) {
    std::cerr << "yaml-cpp: " << error.what() << std::endl;
    return 1;
  }
  return 0;
}
