// A test OpenIGTLink server built on the reference C++ library (OpenIGTLink 1.11, Debian's
// libopenigtlink-dev), for the interop test of smactl's tracker client
// (tests/test_tracker_igtl_cxx.py).
//
// Usage: igtl_test_server PORT B11 B12 B13 BX B21 ... BZ  T11 ... TZ
//   (base and tip poses: 3x4 [R|t], row by row, translation in mm)
//
// Serves one client at a time; per connection, at 50 Hz, one frame of:
//   - TRANSFORM "BaseToTracker", header v1, via igtl::TransformMessage;
//   - TRANSFORM "TipToTracker", header v2 on even frames and v3 on odd ones, with metadata
//     "Comment" in ISO-8859-1 (MIBenum 4) and "TransformStatus" = "OK" (US-ASCII). The 1.11
//     library writes only v1 headers, so this message is assembled from the library's C layer
//     (igtl_header, igtl_transform byte-order conversion, crc64) plus the extended header and
//     metadata of the v2/v3 protocol;
//   - STRING whose device name is not UTF-8 ("Sonde" + 0xE9, ISO-8859-1 e-acute);
//   - every 25th frame, a 20 MiB IMAGE (256 x 256 x 320 uint8) via igtl::ImageMessage.
// Both transforms of a frame carry the same time stamp. Prints "listening PORT", "client",
// "image N" and "gone" lines (flushed) for the test to follow.

#include <sys/socket.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "igtlImageMessage.h"
#include "igtlOSUtil.h"
#include "igtlServerSocket.h"
#include "igtlStringMessage.h"
#include "igtlTimeStamp.h"
#include "igtlTransformMessage.h"
#include "igtl_header.h"
#include "igtl_transform.h"
#include "igtl_util.h"

static_assert(sizeof(igtl_header) == IGTL_HEADER_SIZE, "igtl_header must be 58 bytes");

namespace {

void put_u16(std::vector<unsigned char>& b, unsigned v) {
  b.push_back((v >> 8) & 0xFF);
  b.push_back(v & 0xFF);
}

void put_u32(std::vector<unsigned char>& b, unsigned long v) {
  for (int s = 24; s >= 0; s -= 8) b.push_back((v >> s) & 0xFF);
}

void put_bytes(std::vector<unsigned char>& b, const std::string& s) {
  b.insert(b.end(), s.begin(), s.end());
}

// The tip TRANSFORM with an extended header and metadata (header version 2 or 3).
std::vector<unsigned char> tip_v2(const float pose[12], igtlUint64 stamp, int version) {
  struct Entry { std::string key; unsigned mib; std::string value; };
  const Entry meta[] = {
      {"Comment", 4, "Genauigkeit \xB1" "0,5 mm, Kalibrierung 12\xB0 S\xFC" "d"},  // ISO-8859-1
      {"TransformStatus", 3, "OK"},
  };
  std::vector<unsigned char> meta_header, meta_body, body;
  put_u16(meta_header, 2);
  for (const Entry& e : meta) {
    put_u16(meta_header, e.key.size());
    put_u16(meta_header, e.mib);
    put_u32(meta_header, e.value.size());
    put_bytes(meta_body, e.key);
    put_bytes(meta_body, e.value);
  }
  put_u16(body, 12);  // extended header size
  put_u16(body, meta_header.size());
  put_u32(body, meta_body.size());
  put_u32(body, 0);  // message id
  igtl_float32 t[12];
  for (int c = 0; c < 3; ++c)  // rotation column by column, then translation
    for (int r = 0; r < 3; ++r) t[c * 3 + r] = pose[r * 4 + c];
  for (int r = 0; r < 3; ++r) t[9 + r] = pose[r * 4 + 3];
  igtl_transform_convert_byte_order(t);
  const unsigned char* tb = reinterpret_cast<const unsigned char*>(t);
  body.insert(body.end(), tb, tb + sizeof(t));
  body.insert(body.end(), meta_header.begin(), meta_header.end());
  body.insert(body.end(), meta_body.begin(), meta_body.end());

  igtl_header h;
  std::memset(&h, 0, sizeof(h));
  h.version = version;
  std::strncpy(h.name, "TRANSFORM", IGTL_HEADER_TYPE_SIZE);
  std::strncpy(h.device_name, "TipToTracker", IGTL_HEADER_NAME_SIZE);
  h.timestamp = stamp;
  h.body_size = body.size();
  h.crc = crc64(body.data(), body.size(), 0ULL);
  igtl_header_convert_byte_order(&h);
  std::vector<unsigned char> out(reinterpret_cast<unsigned char*>(&h),
                                 reinterpret_cast<unsigned char*>(&h) + sizeof(h));
  out.insert(out.end(), body.begin(), body.end());
  return out;
}

// The library's ServerSocket without SO_REUSEADDR cannot listen again on a port whose last
// connection it closed (TIME_WAIT): the test restarts the server on the same port.
class ReusableServerSocket : public igtl::ServerSocket {
 public:
  typedef ReusableServerSocket Self;
  typedef igtl::ServerSocket Superclass;
  typedef igtl::SmartPointer<Self> Pointer;
  typedef igtl::SmartPointer<const Self> ConstPointer;
  igtlTypeMacro(ReusableServerSocket, igtl::ServerSocket);
  igtlNewMacro(ReusableServerSocket);

  int Listen(int port) {
    m_SocketDescriptor = CreateSocket();
    if (m_SocketDescriptor < 0) return -1;
    int on = 1;
    setsockopt(m_SocketDescriptor, SOL_SOCKET, SO_REUSEADDR, &on, sizeof(on));
    if (BindSocket(m_SocketDescriptor, port) != 0 ||
        igtl::Socket::Listen(m_SocketDescriptor) != 0) {
      CloseSocket(m_SocketDescriptor);
      m_SocketDescriptor = -1;
      return -1;
    }
    return 0;
  }

 protected:
  ReusableServerSocket() {}
  ~ReusableServerSocket() {}
};

}  // namespace

int main(int argc, char* argv[]) {
  if (argc != 26) {
    std::fprintf(stderr, "usage: %s PORT <base 3x4 row-major, mm> <tip 3x4 row-major, mm>\n",
                 argv[0]);
    return 2;
  }
  std::signal(SIGPIPE, SIG_IGN);
  const int port = std::atoi(argv[1]);
  float base[12], tip[12];
  for (int i = 0; i < 12; ++i) {
    base[i] = std::strtof(argv[2 + i], nullptr);
    tip[i] = std::strtof(argv[14 + i], nullptr);
  }

  ReusableServerSocket::Pointer server = ReusableServerSocket::New();
  if (server->Listen(port) < 0) {
    std::fprintf(stderr, "cannot listen on port %d\n", port);
    return 1;
  }
  std::printf("listening %d\n", port);
  std::fflush(stdout);

  igtl::ImageMessage::Pointer image = igtl::ImageMessage::New();
  image->SetDimensions(256, 256, 320);
  image->SetSpacing(1.0f, 1.0f, 1.0f);
  image->SetScalarTypeToUint8();
  image->SetDeviceName("Image_Reference");
  image->AllocateScalars();
  std::memset(image->GetScalarPointer(), 0x5A, 256 * 256 * 320);
  image->Pack();

  igtl::Matrix4x4 base_m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) base_m[r][c] = r < 3 ? base[r * 4 + c] : (c == 3 ? 1.0f : 0.0f);

  long images = 0;
  for (;;) {
    igtl::ClientSocket::Pointer sock = server->WaitForConnection(100);
    if (!sock.IsNotNull()) continue;
    std::printf("client\n");
    std::fflush(stdout);
    for (long k = 0;; ++k) {
      igtl::TimeStamp::Pointer ts = igtl::TimeStamp::New();
      ts->GetTime();

      igtl::TransformMessage::Pointer bm = igtl::TransformMessage::New();
      bm->SetDeviceName("BaseToTracker");
      bm->SetMatrix(base_m);
      bm->SetTimeStamp(ts);
      bm->Pack();
      if (!sock->Send(bm->GetPackPointer(), bm->GetPackSize())) break;

      std::vector<unsigned char> tm = tip_v2(tip, ts->GetTimeStampUint64(), k % 2 ? 3 : 2);
      if (!sock->Send(tm.data(), tm.size())) break;

      igtl::StringMessage::Pointer sm = igtl::StringMessage::New();
      sm->SetDeviceName("Sonde\xE9");
      sm->SetString("not a pose");
      sm->SetTimeStamp(ts);
      sm->Pack();
      if (!sock->Send(sm->GetPackPointer(), sm->GetPackSize())) break;

      if (k % 25 == 0) {
        if (!sock->Send(image->GetPackPointer(), image->GetPackSize())) break;
        std::printf("image %ld\n", ++images);
        std::fflush(stdout);
      }
      igtl::Sleep(20);
    }
    sock->CloseSocket();
    std::printf("gone\n");
    std::fflush(stdout);
  }
}
