// A Fast DDS participant that does not check its own permissions before it creates a
// DataWriter: preloaded (LD_PRELOAD) into fastdds_peer, it replaces the builtin
// Access-Permissions plugin's local check, so that a camera whose signed permissions do not
// let it publish on the camera topic still writes there. What stops it then is the remote's
// check of those permissions (check_remote_datawriter), which is what the test shows of cbl.
//
// Fast DDS 2.9 (Debian bookworm's libfastrtps) exports the method with default visibility and
// its vtable slot is a symbol relocation (R_X86_64_64), so a definition loaded first wins.
// Only the mangled name has to match; the types are declared, not defined.

#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

namespace eprosima {
namespace fastrtps {
namespace rtps {
namespace security {

class Handle;
class SecurityException;

class Permissions {
public:
    bool check_create_datawriter(const Handle& local_handle, const uint32_t domain_id,
                                 const std::string& topic_name,
                                 const std::vector<std::string>& partitions,
                                 SecurityException& exception);
};

bool Permissions::check_create_datawriter(const Handle&, const uint32_t,
                                          const std::string& topic_name,
                                          const std::vector<std::string>&,
                                          SecurityException&)
{
    std::fprintf(stderr, "skip_local_write_check: writer on %s allowed without a check\n",
                 topic_name.c_str());
    return true;
}

}  // namespace security
}  // namespace rtps
}  // namespace fastrtps
}  // namespace eprosima
