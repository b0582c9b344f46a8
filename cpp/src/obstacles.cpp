#include "dcdc/obstacles.hpp"

#include <cmath>
#include <sstream>

namespace dcdc {

std::string ConvexPiece::IsValid() const {
  std::ostringstream s;
  if (directions.cols() == 0) s << "a piece needs at least one direction";
  if (support.size() != directions.cols()) {
    s << directions.cols() << " directions but " << support.size() << " support values";
  } else if (!directions.allFinite() || !support.allFinite()) {
    s << "directions and support values must be finite";
  } else {
    for (Eigen::Index k = 0; k < directions.cols(); ++k) {
      const double norm = directions.col(k).lpNorm<1>();
      if (std::abs(norm - 1.0) > 1e-9) {
        s << "direction " << k << " has |y|_1 = " << norm << ", not 1";
        break;
      }
    }
  }
  return s.str();
}

std::string Obstacle::IsValid() const {
  if (pieces.empty()) return "an obstacle needs at least one piece";
  for (size_t k = 0; k < pieces.size(); ++k) {
    const std::string problem = pieces[k].IsValid();
    if (!problem.empty()) return "piece " + std::to_string(k) + ": " + problem;
  }
  if (!(t_begin <= t_end)) return "its active times must have t_begin <= t_end";
  if (!lower.allFinite() || !upper.allFinite() || (lower.array() > upper.array()).any()) {
    return "its bounding box must be finite with lower <= upper";
  }
  return "";
}

double OutsideClearance(const std::vector<ConvexPiece>& pieces, const Eigen::Vector3d& p,
                        Eigen::Vector3d* direction) {
  double nearest = std::numeric_limits<double>::infinity();
  for (const ConvexPiece& piece : pieces) {
    Eigen::Index best = 0;
    double away = -std::numeric_limits<double>::infinity();
    for (Eigen::Index k = 0; k < piece.directions.cols(); ++k) {
      const double value = piece.directions.col(k).dot(p) - piece.support[k];
      if (value > away) {
        away = value;
        best = k;
      }
    }
    if (away < nearest) {
      nearest = away;
      if (direction != nullptr) *direction = piece.directions.col(best);
    }
  }
  return nearest;
}

double InsideClearance(const ConvexPiece& piece, const Eigen::Vector3d& p, Eigen::Vector3d* direction) {
  Eigen::Index best = 0;
  double inside = std::numeric_limits<double>::infinity();
  for (Eigen::Index k = 0; k < piece.directions.cols(); ++k) {
    const double value = piece.support[k] - piece.directions.col(k).dot(p);
    if (value < inside) {
      inside = value;
      best = k;
    }
  }
  if (direction != nullptr) *direction = -piece.directions.col(best);
  return inside;
}

double InsideAnyClearance(const std::vector<ConvexPiece>& pieces, const Eigen::Vector3d& p,
                          Eigen::Vector3d* direction) {
  double deepest = -std::numeric_limits<double>::infinity();
  Eigen::Vector3d gradient;
  for (const ConvexPiece& piece : pieces) {
    const double inside = InsideClearance(piece, p, &gradient);
    if (inside > deepest) {
      deepest = inside;
      if (direction != nullptr) *direction = gradient;
    }
  }
  return deepest;
}

}  // namespace dcdc
