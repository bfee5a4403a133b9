// A ROS 2 camera and vehicle on eProsima Fast DDS (Debian's libfastrtps-dev 2.9), ROS 2's
// default middleware, as rmw_fastrtps_cpp puts them on the wire: ROS type names, rt/ rq/ rr/
// topic prefixes, XCDR1 little-endian payloads, and services with the Enhanced mapping of
// rmw_fastrtps (the reply's related_sample_identity is the request's sample identity, its writer
// GUID replaced by the client's response reader when the request names one), so `cbl fly` is
// tested against the middleware most drivers run on.
//
// Messages are written and read as CDR bytes by hand (no fastddsgen): one TopicDataType that
// carries a payload as it is, under the type name given.
//
//   fastdds_peer --vehicle generic|ardrone|tello|mavros --image FILE [--raw W H] [--frames N] [--fps F]
//                [--listen S] [--best-effort] [--busy N] [--refuse N] [--match-timeout S]
//                [--pad-frames] [--wait-commands] [--first-acknowledged] [--stamp-offset NS]
//
// --pad-frames: frame i carries i % 4 zero bytes after the image (a JPEG decoder stops at its
// end marker), so the camera's payloads end at every offset modulo 4 — the DATA submessage's
// alignment padding differs from frame to frame. JPEG frames only.
// --stamp-offset NS: added to every frame's stamp (a peer run on a shifted clock stamps its
// frames on the real one).
// --wait-commands: publish the first frame only once the command reader is matched too (under
// DDS Security each pair of endpoints is keyed on its own: Twists written before this
// vehicle's reader has the navigator's keys are not delivered to it).
// --first-acknowledged: after the first frame, wait until every matched reader acknowledged it
// (reliable; the camera's heartbeats every 50 ms), then publish the rest on schedule. Under DDS
// Security a reader can decode this writer's samples only once it holds the writer's key, which
// the writer sends when it matches the reader: a frame that arrives first is repaired from the
// writer's history (5 frames deep) when the key is in, or lost if the key took longer than that
// (seen once, the first frame, with the test suite on four workers on two cores).
//
// prints one JSON object: the stamps published, the Twists and lands received, every service
// request with its answer.
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/publisher/qos/DataWriterQos.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/subscriber/qos/DataReaderQos.hpp>
#include <fastdds/dds/topic/TopicDataType.hpp>
#include <fastdds/rtps/common/WriteParams.h>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>

#include "cdr_bytes.hpp"

#include <execinfo.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

using namespace eprosima::fastdds::dds;

// A crash's backtrace on stderr (the test prints it), then the signal's own exit.
static void crashed(int sig) {
  void* frames[64];
  int n = backtrace(frames, 64);
  const char msg[] = "fastdds_peer: crashed, backtrace:\n";
  (void)!write(2, msg, sizeof msg - 1);
  backtrace_symbols_fd(frames, n, 2);
  signal(sig, SIG_DFL);
  raise(sig);
}

// The peer's exit, on every path once a participant exists: its report flushed, and no
// teardown. Fast DDS 2.9 crashes (SIGSEGV) now and then deleting a secured participant at exit
// (DomainParticipantFactory's destructor → EDPSimple::removeLocalWriter →
// WriterHistory::add_change; seen in about one secured run in twenty, and in every run whose
// camera writer was refused), which would lose the report; the process's exit frees the rest.
[[noreturn]] static void finish(int code) {
  std::fflush(stdout);
  std::fflush(stderr);
  std::_Exit(code);
}

static double monotonic() {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

static std::string json_escape(const std::string& s) {
  std::ostringstream o;
  for (unsigned char c : s) {
    if (c == '"' || c == '\\') {
      o << '\\' << c;
    } else if (c < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\u%04x", c);
      o << buf;
    } else {
      o << c;
    }
  }
  return o.str();
}

static std::string num(double v) {
  if (std::isnan(v)) return "NaN";
  std::ostringstream o;
  o.precision(17);
  o << v;
  return o.str();
}

struct Peer {
  DomainParticipant* dp = nullptr;
  Publisher* pub = nullptr;
  Subscriber* sub = nullptr;
  std::map<std::string, TypeSupport> types;

  Topic* topic(const std::string& name, const std::string& type) {
    if (!types.count(type)) {
      TypeSupport t(new BytesType(type));
      t.register_type(dp);
      types.emplace(type, t);
    }
    return dp->create_topic(name, type, TOPIC_QOS_DEFAULT);
  }
  DataWriter* writer(const std::string& name, const std::string& type, bool reliable, int depth,
                     double heartbeat_s = 0) {
    DataWriterQos q = DATAWRITER_QOS_DEFAULT;
    if (heartbeat_s > 0) {  // else Fast DDS's 3 s
      q.reliable_writer_qos().times.heartbeatPeriod =
          eprosima::fastrtps::Duration_t(heartbeat_s);
    }
    q.reliability().kind = reliable ? RELIABLE_RELIABILITY_QOS : BEST_EFFORT_RELIABILITY_QOS;
    q.durability().kind = VOLATILE_DURABILITY_QOS;
    q.history().kind = KEEP_LAST_HISTORY_QOS;
    q.history().depth = depth;
    // rmw_fastrtps' default: asynchronous publication (large frames go in fragments).
    q.publish_mode().kind = ASYNCHRONOUS_PUBLISH_MODE;
    return pub->create_datawriter(topic(name, type), q);
  }
  DataReader* reader(const std::string& name, const std::string& type, bool reliable) {
    DataReaderQos q = DATAREADER_QOS_DEFAULT;
    q.reliability().kind = reliable ? RELIABLE_RELIABILITY_QOS : BEST_EFFORT_RELIABILITY_QOS;
    q.durability().kind = VOLATILE_DURABILITY_QOS;
    q.history().kind = KEEP_LAST_HISTORY_QOS;
    q.history().depth = 100;
    return sub->create_datareader(topic(name, type), q);
  }
};

// A ROS 2 service as rmw_fastrtps serves it.
struct Service {
  std::string name;
  DataReader* requests;
  DataWriter* replies;
};

int main(int argc, char** argv) {
  signal(SIGSEGV, crashed);
  signal(SIGABRT, crashed);
  std::string vehicle = "generic", image_path;
  int frames = 60, busy = 0, refuse = 0, raw_w = 0, raw_h = 0;
  double fps = 30, listen = 5, match_timeout = 20;
  bool best_effort = false;
  bool pad_frames = false;
  bool wait_commands = false;
  bool first_acknowledged = false;
  long long stamp_offset = 0;
  std::string security;  // an enclave directory: join under DDS Security
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto next = [&]() { return std::string(i + 1 < argc ? argv[++i] : ""); };
    if (a == "--vehicle") vehicle = next();
    else if (a == "--image") image_path = next();
    else if (a == "--frames") frames = std::stoi(next());
    else if (a == "--fps") fps = std::stod(next());
    else if (a == "--listen") listen = std::stod(next());
    else if (a == "--best-effort") best_effort = true;
    else if (a == "--pad-frames") pad_frames = true;
    else if (a == "--wait-commands") wait_commands = true;
    else if (a == "--first-acknowledged") first_acknowledged = true;
    else if (a == "--stamp-offset") stamp_offset = std::stoll(next());
    else if (a == "--match-timeout") match_timeout = std::stod(next());
    else if (a == "--security") security = next();
    else if (a == "--busy") busy = std::stoi(next());
    else if (a == "--refuse") refuse = std::stoi(next());
    else if (a == "--raw") {
      raw_w = std::stoi(next());
      raw_h = std::stoi(next());
    } else {
      std::fprintf(stderr, "unknown argument %s\n", a.c_str());
      return 2;
    }
  }
  std::ifstream f(image_path, std::ios::binary);
  std::vector<uint8_t> image((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  if (image.empty()) {
    std::fprintf(stderr, "no image in %s\n", image_path.c_str());
    return 2;
  }
  bool raw = raw_w > 0;
  if (raw && pad_frames) {
    std::fprintf(stderr, "--pad-frames is for JPEG frames, not --raw\n");
    return 2;
  }
  if (raw && image.size() != static_cast<size_t>(raw_w) * raw_h * 3) {
    std::fprintf(stderr, "%s is not %dx%d bgr8\n", image_path.c_str(), raw_w, raw_h);
    return 2;
  }

  Peer p;
  DomainParticipantQos pq = PARTICIPANT_QOS_DEFAULT;
  // UDP only: the shared-memory transport (a builtin) reaches only other Fast DDS processes,
  // never cbl, and a peer that exits without teardown (finish) would leave its segments in
  // /dev/shm.
  pq.transport().use_builtin_transports = false;
  pq.transport().user_transports.push_back(
      std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>());
  if (!security.empty()) secure_properties(pq, security);
  p.dp = DomainParticipantFactory::get_instance()->create_participant(0, pq);
  if (!p.dp) {
    std::printf("{\"error\":\"the participant was refused\"}\n");
    finish(1);
  }
  p.pub = p.dp->create_publisher(PUBLISHER_QOS_DEFAULT);
  p.sub = p.dp->create_subscriber(SUBSCRIBER_QOS_DEFAULT);

  std::string camera_topic = vehicle == "tello"     ? "rt/image_raw"
                             : vehicle == "ardrone" ? "rt/ardrone/front/image_raw"
                             : raw                  ? "rt/camera/image_raw"
                                                    : "rt/camera/image_raw/compressed";
  std::string camera_type =
      raw ? "sensor_msgs::msg::dds_::Image_" : "sensor_msgs::msg::dds_::CompressedImage_";
  // Acknowledgments come in answer to heartbeats: every 50 ms where the first frame is waited for.
  DataWriter* camera =
      p.writer(camera_topic, camera_type, !best_effort, 5, first_acknowledged ? 0.05 : 0);
  if (!camera) {  // DDS Security's own check: not permitted to publish it
    std::printf("{\"error\":\"the camera writer was refused\"}\n");
    finish(1);
  }
  std::string cmd_topic =
      vehicle == "mavros" ? "rt/mavros/setpoint_velocity/cmd_vel_unstamped" : "rt/cmd_vel";
  // MAVROS subscribes best effort (sensor data); the others reliable.
  DataReader* twists = p.reader(cmd_topic, "geometry_msgs::msg::dds_::Twist_", vehicle != "mavros");
  // ardrone_autonomy: Empty on ardrone/land and ardrone/takeoff.
  DataReader* lands = vehicle == "generic"   ? p.reader("rt/land", "std_msgs::msg::dds_::Empty_", true)
                      : vehicle == "ardrone" ? p.reader("rt/ardrone/land", "std_msgs::msg::dds_::Empty_", true)
                                             : nullptr;
  DataReader* takeoffs =
      vehicle == "ardrone" ? p.reader("rt/ardrone/takeoff", "std_msgs::msg::dds_::Empty_", true)
                           : nullptr;
  std::vector<Service> services;
  DataWriter* tello_response = nullptr;
  auto serve = [&](const std::string& name, const std::string& type) {
    services.push_back({name, p.reader("rq/" + name + "Request", type + "_Request_", true),
                        p.writer("rr/" + name + "Reply", type + "_Response_", true, 10)});
  };
  if (vehicle == "tello") {
    serve("tello_action", "tello_msgs::srv::dds_::TelloAction");
    tello_response = p.writer("rt/tello_response", "tello_msgs::msg::dds_::TelloResponse_", true, 1);
  } else if (vehicle == "mavros") {
    serve("mavros/cmd/land", "mavros_msgs::srv::dds_::CommandTOL");
  }

  std::vector<std::string> twist_json, request_json;
  std::vector<uint64_t> published;
  int land_count = 0, land_asked = 0;
  std::vector<size_t> takeoff_at;  // frames published when each take-off came
  std::vector<std::pair<double, std::string>> tello_answers;  // (due, text)
  const double t0 = monotonic();

  auto drain = [&]() {
    Bytes m;
    SampleInfo info;
    while (twists->take_next_sample(&m, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;
      Reader r(m.cdr);
      double v[6];
      for (double& x : v) x = r.get<double>();
      if (!r.ok) continue;
      std::ostringstream o;
      o << "[" << num(v[0]) << "," << num(v[1]) << "," << num(v[2]) << "," << num(v[3]) << ","
        << num(v[4]) << "," << num(v[5]) << "]";
      twist_json.push_back(o.str());
    }
    if (lands) {
      while (lands->take_next_sample(&m, &info) == ReturnCode_t::RETCODE_OK) {
        if (info.valid_data) land_count++;
      }
    }
    if (takeoffs) {
      while (takeoffs->take_next_sample(&m, &info) == ReturnCode_t::RETCODE_OK) {
        if (info.valid_data) takeoff_at.push_back(published.size());
      }
    }
    for (auto& s : services) {
      while (s.requests->take_next_sample(&m, &info) == ReturnCode_t::RETCODE_OK) {
        if (!info.valid_data) continue;
        // rmw_fastrtps: the request's identity, with the client's response reader when the
        // request names it in related_sample_identity.
        eprosima::fastrtps::rtps::SampleIdentity id = info.sample_identity;
        if (info.related_sample_identity.writer_guid() != eprosima::fastrtps::rtps::GUID_t::unknown()) {
          id.writer_guid() = info.related_sample_identity.writer_guid();
        }
        Reader r(m.cdr);
        Writer reply;
        std::ostringstream entry;
        entry << "{\"t\":" << num(monotonic() - t0) << ",\"service\":\"" << s.name << "\",";
        if (vehicle == "tello") {
          std::string cmd = r.str();
          uint8_t rc = 1;
          if (cmd == "land" && ++land_asked <= busy) rc = 3;
          if (rc == 1) tello_answers.push_back({monotonic() + 0.3, "ok"});
          reply.put<uint8_t>(rc);
          entry << "\"request\":{\"cmd\":\"" << json_escape(cmd) << "\"},\"answer\":{\"rc\":"
                << int(rc) << "}}";
        } else {
          float v[5];
          for (float& x : v) x = r.get<float>();
          bool ok = ++land_asked > refuse;
          reply.put<uint8_t>(ok ? 1 : 0);
          reply.put<uint8_t>(ok ? 0 : 1);
          entry << "\"request\":{\"min_pitch\":" << num(v[0]) << ",\"yaw\":" << num(v[1])
                << ",\"latitude\":" << num(v[2]) << ",\"longitude\":" << num(v[3])
                << ",\"altitude\":" << num(v[4]) << "},\"answer\":{\"success\":"
                << (ok ? "true" : "false") << ",\"result\":" << (ok ? 0 : 1) << "}}";
        }
        eprosima::fastrtps::rtps::WriteParams params;
        params.related_sample_identity(id);
        Bytes out{reply.b};
        s.replies->write(&out, params);
        request_json.push_back(entry.str());
      }
    }
    while (!tello_answers.empty() && tello_answers.front().first <= monotonic()) {
      Writer w;
      w.put<uint8_t>(1);
      w.str(tello_answers.front().second);
      Bytes out{w.b};
      tello_response->write(&out);
      tello_answers.erase(tello_answers.begin());
    }
  };

  const double deadline = monotonic() + match_timeout;
  for (;;) {
    PublicationMatchedStatus st;
    camera->get_publication_matched_status(st);
    SubscriptionMatchedStatus commands;
    twists->get_subscription_matched_status(commands);
    if (st.current_count > 0 && (!wait_commands || commands.current_count > 0)) break;
    if (monotonic() > deadline) {
      std::printf(wait_commands ? "{\"error\":\"cbl never matched the camera and command topics\"}\n"
                                : "{\"error\":\"cbl never matched the camera topic\"}\n");
      finish(1);
    }
    drain();
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  double start = monotonic();
  for (int i = 0; i < frames; ++i) {
    while (monotonic() < start + i / fps) {
      drain();
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    uint64_t stamp = std::chrono::duration_cast<std::chrono::nanoseconds>(
                         std::chrono::system_clock::now().time_since_epoch())
                         .count() +
                     stamp_offset;
    Writer w;
    w.put<int32_t>(static_cast<int32_t>(stamp / 1000000000));
    w.put<uint32_t>(static_cast<uint32_t>(stamp % 1000000000));
    w.str("camera");
    if (raw) {
      w.put<uint32_t>(raw_h);
      w.put<uint32_t>(raw_w);
      w.str("bgr8");
      w.put<uint8_t>(0);
      w.put<uint32_t>(raw_w * 3);
    } else {
      w.str("jpeg");
    }
    if (pad_frames) {
      std::vector<uint8_t> padded(image);
      padded.resize(image.size() + i % 4, 0);
      w.bytes(padded);
    } else {
      w.bytes(image);
    }
    Bytes out{w.b};
    camera->write(&out);
    published.push_back(stamp);
    if (i == 0 && first_acknowledged) {
      const double ack_deadline = monotonic() + match_timeout;
      while (camera->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(0, 20000000)) !=
             ReturnCode_t::RETCODE_OK) {
        if (monotonic() > ack_deadline) {
          std::printf("{\"error\":\"cbl never acknowledged the first frame\"}\n");
          finish(1);
        }
        drain();
      }
      start = monotonic() - 1.0 / fps;  // the rest on schedule from now
    }
  }
  const double end = monotonic() + listen;
  while (monotonic() < end) {
    drain();
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  drain();
  std::ostringstream o;
  o << "{\"published\":[";
  for (size_t i = 0; i < published.size(); ++i) o << (i ? "," : "") << published[i];
  o << "],\"twists\":[";
  for (size_t i = 0; i < twist_json.size(); ++i) o << (i ? "," : "") << twist_json[i];
  o << "],\"lands\":" << land_count << ",\"takeoffs_at_frame\":[";
  for (size_t i = 0; i < takeoff_at.size(); ++i) o << (i ? "," : "") << takeoff_at[i];
  o << "],\"requests\":[";
  for (size_t i = 0; i < request_json.size(); ++i) o << (i ? "," : "") << request_json[i];
  o << "]}";
  std::printf("%s\n", o.str().c_str());
  finish(0);
}
