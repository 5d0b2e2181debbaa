#include <sparse/Camera.h>
#include <sparse/Exceptions.h>

#include <cmath>

namespace sparse {

namespace {
constexpr double kDegToRad = M_PI / 180.0;
}

Camera Camera::lookAt(const openvdb::Vec3d& eye, const openvdb::Vec3d& target, const openvdb::Vec3d& up)
{
    Camera c;
    openvdb::Vec3d f = target - eye;
    if (f.length() < 1e-12) throw ValueError("camera: eye and target coincide");
    f.normalize();
    openvdb::Vec3d r = f.cross(up);
    if (r.length() < 1e-9) throw ValueError("camera: up vector is parallel to the view direction");
    r.normalize();
    c.mEye = eye;
    c.mForward = f;
    c.mRight = r;
    c.mUp = r.cross(f);
    return c;
}

Camera Camera::orbit(const openvdb::Vec3d& centre, double azimuthDeg, double elevationDeg, double distance)
{
    if (!(distance > 0.0)) throw ValueError("camera: orbit distance must be positive");
    const double az = azimuthDeg * kDegToRad, el = elevationDeg * kDegToRad;
    // Azimuth 0: eye anterior (-y), looking +y. Positive azimuth moves the eye towards +x.
    const openvdb::Vec3d dir(std::sin(az) * std::cos(el), -std::cos(az) * std::cos(el), std::sin(el));
    const openvdb::Vec3d eye = centre + distance * dir;
    const bool vertical = std::abs(std::cos(el)) < 1e-6;
    return lookAt(eye, centre, vertical ? openvdb::Vec3d(0, -1, 0) : openvdb::Vec3d(0, 0, 1));
}

Camera Camera::namedView(const std::string& name, const openvdb::Vec3d& centre, double distance)
{
    if (name == "anterior") return orbit(centre, 0, 0, distance);
    if (name == "posterior") return orbit(centre, 180, 0, distance);
    if (name == "left") return orbit(centre, 90, 0, distance);
    if (name == "right") return orbit(centre, -90, 0, distance);
    if (name == "superior") return orbit(centre, 0, 90, distance);
    if (name == "inferior") return orbit(centre, 0, -90, distance);
    throw ValueError("unknown view '" + name
        + "': expected anterior, posterior, left, right, superior or inferior");
}

void Camera::setImageSize(int width, int height)
{
    mWidth = width;
    mHeight = height;
}

void Camera::setPerspective(double fovDeg)
{
    mProjection = Projection::Perspective;
    mFovDeg = fovDeg;
    mTanHalfFov = std::tan(0.5 * fovDeg * kDegToRad);
}

void Camera::setOrthographic(double heightMm)
{
    mProjection = Projection::Orthographic;
    mOrthoHeight = heightMm;
}

void Camera::validate() const
{
    if (mWidth <= 0 || mHeight <= 0 || mWidth > 32768 || mHeight > 32768) {
        throw ValueError("camera: image size must be 1..32768 pixels, got " + std::to_string(mWidth)
            + "x" + std::to_string(mHeight));
    }
    if (mProjection == Projection::Perspective && !(mFovDeg > 0.0 && mFovDeg < 180.0)) {
        throw ValueError("camera: field of view must be in (0, 180) degrees, got " + std::to_string(mFovDeg));
    }
    if (mProjection == Projection::Orthographic && !(mOrthoHeight > 0.0)) {
        throw ValueError("camera: orthographic height must be positive, got " + std::to_string(mOrthoHeight));
    }
}

void Camera::ray(double x, double y, openvdb::Vec3d& origin, openvdb::Vec3d& direction) const
{
    // Normalised device coordinates: u to the right, v up, in units of half the view height.
    const double aspect = double(mWidth) / double(mHeight);
    const double u = (2.0 * x / mWidth - 1.0) * aspect;
    const double v = 1.0 - 2.0 * y / mHeight;
    if (mProjection == Projection::Orthographic) {
        const double h = 0.5 * mOrthoHeight;
        origin = mEye + (u * h) * mRight + (v * h) * mUp;
        direction = mForward;
    } else {
        const double t = mTanHalfFov;
        origin = mEye;
        direction = mForward + (u * t) * mRight + (v * t) * mUp;
        direction.normalize();
    }
}

bool Camera::project(const openvdb::Vec3d& world, double& x, double& y) const
{
    const openvdb::Vec3d d = world - mEye;
    const double depth = d.dot(mForward);
    double u, v;
    if (mProjection == Projection::Orthographic) {
        const double h = 0.5 * mOrthoHeight;
        u = d.dot(mRight) / h;
        v = d.dot(mUp) / h;
    } else {
        if (depth <= 0.0) return false;
        const double t = mTanHalfFov;
        u = d.dot(mRight) / (depth * t);
        v = d.dot(mUp) / (depth * t);
    }
    const double aspect = double(mWidth) / double(mHeight);
    x = (u / aspect + 1.0) * 0.5 * mWidth;
    y = (1.0 - v) * 0.5 * mHeight;
    return true;
}

} // namespace sparse
