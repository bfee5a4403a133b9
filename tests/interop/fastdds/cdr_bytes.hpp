// Fast DDS samples as CDR bytes written and read by hand (no fastddsgen): one TopicDataType that
// carries a payload as it is under the type name given, and XCDR1 little-endian writing and
// reading; and the DDS Security properties of an enclave directory. Shared by fastdds_peer.cpp
// and fastdds_secure.cpp.
#pragma once

#include <fastdds/dds/domain/qos/DomainParticipantQos.hpp>
#include <fastdds/dds/topic/TopicDataType.hpp>

#include <cstdint>
#include <cstring>
#include <functional>
#include <string>
#include <vector>

using eprosima::fastdds::dds::TopicDataType;
using eprosima::fastrtps::rtps::InstanceHandle_t;
using eprosima::fastrtps::rtps::SerializedPayload_t;

// A payload as it is on the wire: the 4-byte encapsulation header, then XCDR1.
struct Bytes {
  std::vector<uint8_t> cdr;
};

class BytesType : public TopicDataType {
 public:
  explicit BytesType(const std::string& name) {
    setName(name.c_str());
    m_typeSize = 16u << 20;
    m_isGetKeyDefined = false;
  }
  bool serialize(void* data, SerializedPayload_t* payload) override {
    auto* b = static_cast<Bytes*>(data);
    if (b->cdr.size() > payload->max_size) return false;
    std::memcpy(payload->data, b->cdr.data(), b->cdr.size());
    payload->length = static_cast<uint32_t>(b->cdr.size());
    payload->encapsulation = CDR_LE;
    return true;
  }
  bool deserialize(SerializedPayload_t* payload, void* data) override {
    auto* b = static_cast<Bytes*>(data);
    b->cdr.assign(payload->data, payload->data + payload->length);
    return true;
  }
  std::function<uint32_t()> getSerializedSizeProvider(void* data) override {
    return [data]() { return static_cast<uint32_t>(static_cast<Bytes*>(data)->cdr.size()); };
  }
  void* createData() override { return new Bytes(); }
  void deleteData(void* data) override { delete static_cast<Bytes*>(data); }
  bool getKey(void*, InstanceHandle_t*, bool) override { return false; }
};

// XCDR1 little-endian, alignment from the end of the encapsulation header.
class Writer {
 public:
  std::vector<uint8_t> b{0x00, 0x01, 0x00, 0x00};
  void align(size_t n) {
    while ((b.size() - 4) % n) b.push_back(0);
  }
  template <typename T>
  void put(T v) {
    align(sizeof(T));
    uint8_t raw[sizeof(T)];
    std::memcpy(raw, &v, sizeof(T));
    b.insert(b.end(), raw, raw + sizeof(T));
  }
  void str(const std::string& s) {
    put<uint32_t>(static_cast<uint32_t>(s.size() + 1));
    b.insert(b.end(), s.begin(), s.end());
    b.push_back(0);
  }
  void bytes(const std::vector<uint8_t>& v) {
    put<uint32_t>(static_cast<uint32_t>(v.size()));
    b.insert(b.end(), v.begin(), v.end());
  }
};

class Reader {
 public:
  explicit Reader(const std::vector<uint8_t>& b) : b_(b) {}
  bool ok = true;
  template <typename T>
  T get() {
    while ((pos_ - 4) % sizeof(T)) pos_++;
    T v{};
    if (pos_ + sizeof(T) > b_.size()) {
      ok = false;
      return v;
    }
    std::memcpy(&v, b_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return v;
  }
  std::string str() {
    uint32_t n = get<uint32_t>();
    if (!ok || n == 0 || pos_ + n > b_.size()) {
      ok = false;
      return {};
    }
    std::string s(reinterpret_cast<const char*>(b_.data() + pos_), n - 1);
    pos_ += n;
    return s;
  }

 private:
  const std::vector<uint8_t>& b_;
  size_t pos_ = 4;
};

// The builtin plugins (PKI-DH, Access-Permissions, AES-GCM-GMAC) on an enclave directory under
// rmw's file names (Fast DDS wants file:// URIs).
inline void secure_properties(eprosima::fastdds::dds::DomainParticipantQos& pq,
                              const std::string& dir) {
  auto& p = pq.properties().properties();
  auto f = [&](const char* name) { return "file://" + dir + "/" + name; };
  p.emplace_back("dds.sec.auth.plugin", "builtin.PKI-DH");
  p.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_ca", f("identity_ca.cert.pem"));
  p.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_certificate", f("cert.pem"));
  p.emplace_back("dds.sec.auth.builtin.PKI-DH.private_key", f("key.pem"));
  p.emplace_back("dds.sec.access.plugin", "builtin.Access-Permissions");
  p.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions_ca", f("permissions_ca.cert.pem"));
  p.emplace_back("dds.sec.access.builtin.Access-Permissions.governance", f("governance.p7s"));
  p.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions", f("permissions.p7s"));
  p.emplace_back("dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC");
}
