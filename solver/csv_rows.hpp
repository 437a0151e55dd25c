// The one CSV reader of the task files (a trajectory's t,x,y,theta,v,omega, a
// path's x,y): a header line, then one row of finite numbers per line. Blank
// lines are skipped and a trailing CR is dropped (files written on Windows).
// Header-only: the config's task parser does not link the solver.
#pragma once

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace nmpc {

// Calls row(values, where) for each data row of the file at `path`, values
// holding as many numbers as the header has columns, where = "path:line" (for
// the caller's own checks). The header must be exactly `header`, or
// `alternative` when that is not empty (returns which: 0 or 1). Throws
// std::runtime_error naming the file and the line: cannot open, a wrong
// header, a wrong column count, a cell that is not a finite number (naming it
// and its column).
template <class RowFn>
int for_each_csv_row(const std::string& path, std::string header, RowFn&& row, const std::string& alternative = "") {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open file");
  const std::string allowed = "'" + header + "'" + (alternative.empty() ? "" : " or '" + alternative + "'");
  int which = 0, columns = 1;
  std::vector<double> values;
  std::string line, cell;
  int lineno = 0;
  bool have_header = false;
  while (std::getline(in, line)) {
    ++lineno;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const std::string where = path + ":" + std::to_string(lineno);
    if (!have_header) {
      if (!alternative.empty() && line == alternative) {
        header = alternative;
        which = 1;
      }
      if (line != header) throw std::runtime_error(where + ": header must be " + allowed + ", got '" + line + "'");
      for (char ch : header) columns += ch == ',';
      values.resize(columns);
      have_header = true;
      continue;
    }
    std::istringstream ss(line);
    int n = 0;
    while (std::getline(ss, cell, ',')) {
      if (n == columns) throw std::runtime_error(where + ": expected " + std::to_string(columns) + " columns (" + header + ")");
      char* end = nullptr;
      values[n] = std::strtod(cell.c_str(), &end);
      if (cell.empty() || *end != '\0' || !std::isfinite(values[n]))
        throw std::runtime_error(where + ": bad number '" + cell + "' in column " + std::to_string(n + 1));
      ++n;
    }
    if (n != columns) throw std::runtime_error(where + ": expected " + std::to_string(columns) + " columns (" + header + ")");
    row(static_cast<const std::vector<double>&>(values), where);
  }
  if (!have_header) throw std::runtime_error(path + ": empty file (expected the header " + allowed + ")");
  return which;
}

}  // namespace nmpc
