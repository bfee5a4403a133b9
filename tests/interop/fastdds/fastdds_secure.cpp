// Two Fast DDS participants under DDS Security (Debian's Fast DDS 2.9 with its builtin
// PKI-DH, Access-Permissions and AES-GCM-GMAC plugins), each with an SROS2 enclave directory:
// the test of the keystores `cbl security` makes, by the plugins ROS 2 uses by default.
//
//   fastdds_secure pub ENCLAVE_DIR COUNT     publishes COUNT samples at 20 Hz on rt/cbl_secure
//   fastdds_secure sub ENCLAVE_DIR SECONDS   prints how many it took in SECONDS
//
// Exit 1 when the secured participant cannot be made (its identity or permissions refused).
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

#include "cdr_bytes.hpp"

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

int main(int argc, char** argv) {
  if (argc < 4) return 2;
  std::string mode = argv[1], dir = argv[2];
  double n = std::stod(argv[3]);
  DomainParticipantQos pq = PARTICIPANT_QOS_DEFAULT;
  secure_properties(pq, dir);
  auto* dp = DomainParticipantFactory::get_instance()->create_participant(0, pq);
  if (!dp) {
    std::printf("{\"error\":\"the secured participant was refused\"}\n");
    return 1;
  }
  TypeSupport t(new BytesType("std_msgs::msg::dds_::String_"));
  t.register_type(dp);
  auto* topic = dp->create_topic("rt/cbl_secure", "std_msgs::msg::dds_::String_", TOPIC_QOS_DEFAULT);
  int count = 0;
  if (mode == "pub") {
    auto* w = dp->create_publisher(PUBLISHER_QOS_DEFAULT)->create_datawriter(topic, DATAWRITER_QOS_DEFAULT);
    if (!w) {
      std::printf("{\"error\":\"the writer was refused\"}\n");
      return 1;
    }
    std::this_thread::sleep_for(std::chrono::seconds(2));  // the handshake
    for (int i = 0; i < static_cast<int>(n); ++i) {
      Writer cdr;
      cdr.str("secret frame " + std::to_string(i));
      Bytes b{cdr.b};
      if (w->write(&b)) count++;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    std::this_thread::sleep_for(std::chrono::seconds(1));
    std::printf("{\"written\":%d}\n", count);
  } else {
    DataReaderQos q = DATAREADER_QOS_DEFAULT;
    q.reliability().kind = RELIABLE_RELIABILITY_QOS;
    q.history().kind = KEEP_ALL_HISTORY_QOS;
    auto* r = dp->create_subscriber(SUBSCRIBER_QOS_DEFAULT)->create_datareader(topic, q);
    if (!r) {
      std::printf("{\"error\":\"the reader was refused\"}\n");
      return 1;
    }
    auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<long>(n * 1000));
    Bytes m;
    SampleInfo info;
    while (std::chrono::steady_clock::now() < end) {
      while (r->take_next_sample(&m, &info) == ReturnCode_t::RETCODE_OK) {
        if (info.valid_data) count++;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    std::printf("{\"taken\":%d}\n", count);
  }
  dp->delete_contained_entities();
  DomainParticipantFactory::get_instance()->delete_participant(dp);
  return 0;
}
