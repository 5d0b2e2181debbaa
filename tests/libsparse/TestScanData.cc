// ScanData: the byte-level checks every reader shares (streams, trailing data, non-finite values).
#include <gtest/gtest.h>
