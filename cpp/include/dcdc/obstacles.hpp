// Obstacles and keep-in regions (geofences), as the certificate and the fit
// see them (docs/safety.md, "Obstacles"; the paper's closing "next step":
// windows of different shapes and sizes).
//
// Distances are Chebyshev (max over axes), as everywhere in the safety
// model: a vehicle stays within delta of its desired position p on each axis
// and fits in a box of half-side epsilon, so it touches nothing while every
// point of an obstacle is more than m = delta + epsilon from p on some axis.
//
// A convex piece P is kept as directions y_k with |y_k|_1 = 1 and their
// support values h_k = max over x in P of y_k . x. For any point p and any
// x in P, y_k . (p - x) <= |y_k|_1 |p - x|_inf, so
//   dist_inf(p, P) >= max_k (y_k . p - h_k).                          (O1)
// With the face normals of P, the six axes and the cross products of P's
// edges with the axes (the face normals of P + [-1, 1]^3, the Minkowski sum
// with the unit cube), (O1) holds with equality: dcdc.obstacles builds those
// directions, so for P's own geometry the bound is exact, not just safe.
// An obstacle is a union of pieces (a wall with windows is cut into convex
// pieces around them); its distance is the smallest over its pieces.
//
// A keep-in region G is one convex piece given by its faces y_k . x <= h_k
// (|y_k|_1 = 1). A box of half-side m around p lies in G exactly when
//   min_k (h_k - y_k . p) >= m,                                         (O2)
// since max over the box of y . x is y . p + m |y|_1.
#pragma once

#include <Eigen/Core>
#include <limits>
#include <string>
#include <vector>

namespace dcdc {

// One convex piece: column k of `directions` is y_k (|y_k|_1 = 1), support[k]
// is h_k in metres (see O1 and O2 above).
struct ConvexPiece {
  Eigen::Matrix3Xd directions;
  Eigen::VectorXd support;

  // "" when usable: as many support values as directions, all finite,
  // every |y_k|_1 = 1 (within 1e-9).
  std::string IsValid() const;
};

// An obstacle: a union of convex pieces, there for t in [t_begin, t_end]
// seconds (the whole plan by default), inside the box [lower, upper] (used to
// skip vehicles far from it; it must contain every piece).
struct Obstacle {
  std::vector<ConvexPiece> pieces;
  double t_begin = -std::numeric_limits<double>::infinity();
  double t_end = std::numeric_limits<double>::infinity();
  Eigen::Vector3d lower = Eigen::Vector3d::Zero(), upper = Eigen::Vector3d::Zero();

  bool ActiveDuring(double ta, double tb) const { return tb >= t_begin && ta <= t_end; }
  std::string IsValid() const;
};

// A keep-in region; no directions: no geofence.
struct Geofence {
  ConvexPiece region;
  bool enabled() const { return region.directions.cols() > 0; }
};

// Lower bound (O1) on the Chebyshev distance from p to the obstacle (m),
// exact for directions built as above; negative inside a piece. If given,
// *direction receives the y_k that attains it (its gradient in p).
double OutsideClearance(const std::vector<ConvexPiece>& pieces, const Eigen::Vector3d& p,
                        Eigen::Vector3d* direction = nullptr);

// (O2): how far p is inside the piece, min_k (h_k - y_k . p) (m), negative
// outside. *direction receives the gradient in p, -y_k of the nearest face.
double InsideClearance(const ConvexPiece& piece, const Eigen::Vector3d& p,
                       Eigen::Vector3d* direction = nullptr);

// The largest InsideClearance over the pieces: how far p is inside their
// union (a vehicle in a wall's slab must be inside one of its windows).
double InsideAnyClearance(const std::vector<ConvexPiece>& pieces, const Eigen::Vector3d& p,
                          Eigen::Vector3d* direction = nullptr);

}  // namespace dcdc
