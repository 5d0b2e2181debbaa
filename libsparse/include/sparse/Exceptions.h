/// @file Exceptions.h
/// @brief Exceptions thrown by libsparse. The library never exits or prints; tools catch
/// these in main, print the message on one line and exit non-zero.
///
/// Messages name what went wrong, where (file, modality, field), what was expected and
/// what was found, e.g. "scan.raw: truncated raw file: expected 1048576 bytes, got 1000".
#pragma once

#include <stdexcept>
#include <string>

namespace sparse {

/// Base of every exception libsparse throws.
class Exception : public std::runtime_error
{
public:
    using std::runtime_error::runtime_error;
};

/// A file could not be opened, read or written.
class IoError : public Exception
{
public:
    using Exception::Exception;
};

/// A file was read but its contents are malformed or unsupported.
class FormatError : public Exception
{
public:
    using Exception::Exception;
};

/// An argument or parameter value is out of range, inconsistent or unknown.
class ValueError : public Exception
{
public:
    using Exception::Exception;
};

/// A lookup by name failed (unknown modality, unknown field).
class KeyError : public Exception
{
public:
    using Exception::Exception;
};

/// A computation would need more memory than the memory budget allows (Resources.h).
class ResourceError : public Exception
{
public:
    using Exception::Exception;
};

/// A long computation was stopped by its interrupter.
class InterruptedError : public Exception
{
public:
    using Exception::Exception;
};

} // namespace sparse
