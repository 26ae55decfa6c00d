// Status / StatusOr: codes, messages, ToString, LOCUS_RETURN_IF_ERROR.
#include "common/status.h"

#include <memory>
#include <string>
#include <utility>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace locus {
namespace {

using ::testing::HasSubstr;

TEST(StatusTest, DefaultIsOk) {
  Status s;
  EXPECT_TRUE(s.ok());
  EXPECT_EQ(s.code(), StatusCode::kOk);
  EXPECT_EQ(s.message(), "");
  EXPECT_EQ(s.ToString(), "OK");
  EXPECT_TRUE(Status::Ok().ok());
  EXPECT_EQ(Status::Ok().ToString(), "OK");
}

TEST(StatusTest, HelpersSetCodeAndMessage) {
  struct Case {
    Status status;
    StatusCode code;
    const char* text;
  };
  const Case cases[] = {
      {InvalidArgument("bad value"), StatusCode::kInvalidArgument, "INVALID_ARGUMENT: bad value"},
      {NotFound("no file"), StatusCode::kNotFound, "NOT_FOUND: no file"},
      {DataLoss("truncated"), StatusCode::kDataLoss, "DATA_LOSS: truncated"},
      {FailedPrecondition("not ready"), StatusCode::kFailedPrecondition,
       "FAILED_PRECONDITION: not ready"},
      {Internal("oops"), StatusCode::kInternal, "INTERNAL: oops"},
      {Status(StatusCode::kUnavailable, "peer down"), StatusCode::kUnavailable,
       "UNAVAILABLE: peer down"},
  };
  for (const Case& c : cases) {
    EXPECT_FALSE(c.status.ok()) << c.text;
    EXPECT_EQ(c.status.code(), c.code) << c.text;
    EXPECT_EQ(c.status.ToString(), c.text);
  }
  EXPECT_EQ(InvalidArgument("env.num_agents = 0").message(), "env.num_agents = 0");
}

TEST(StatusTest, ExplicitOkCodeIsOk) {
  Status s(StatusCode::kOk, "ignored");
  EXPECT_TRUE(s.ok());
  EXPECT_EQ(s.ToString(), "OK");
}

TEST(StatusOrTest, HoldsValue) {
  StatusOr<int> v(42);
  ASSERT_TRUE(v.ok());
  EXPECT_TRUE(v.status().ok());
  EXPECT_EQ(v.value(), 42);
  EXPECT_EQ(*v, 42);
  *v = 7;
  EXPECT_EQ(v.value(), 7);

  StatusOr<std::string> s(std::string("hello"));
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->size(), 5u);
}

TEST(StatusOrTest, HoldsError) {
  StatusOr<int> v(NotFound("missing thing"));
  EXPECT_FALSE(v.ok());
  EXPECT_EQ(v.status().code(), StatusCode::kNotFound);
  EXPECT_EQ(v.status().message(), "missing thing");
}

TEST(StatusOrTest, OkStatusWithoutValueBecomesInternalError) {
  StatusOr<int> v(Status::Ok());
  EXPECT_FALSE(v.ok());
  EXPECT_EQ(v.status().code(), StatusCode::kInternal);
}

TEST(StatusOrTest, MoveOnlyValue) {
  StatusOr<std::unique_ptr<int>> v(std::make_unique<int>(5));
  ASSERT_TRUE(v.ok());
  std::unique_ptr<int> p = std::move(v).value();
  ASSERT_NE(p, nullptr);
  EXPECT_EQ(*p, 5);
}

TEST(StatusOrDeathTest, ValueOnErrorAborts) {
  StatusOr<int> v(InvalidArgument("env.window = 6 must be odd"));
  EXPECT_DEATH((void)v.value(), "env.window = 6 must be odd");
}

// LOCUS_RETURN_IF_ERROR: returns the first error, and runs nothing after it.
Status Step(int i, int fail_at, int* ran) {
  ++*ran;
  if (i == fail_at) return InvalidArgument("step " + std::to_string(i) + " failed");
  return Status::Ok();
}

Status RunSteps(int fail_at, int* ran) {
  for (int i = 0; i < 3; ++i) LOCUS_RETURN_IF_ERROR(Step(i, fail_at, ran));
  return Status::Ok();
}

TEST(ReturnIfErrorTest, PropagatesFirstErrorAndStops) {
  int ran = 0;
  Status s = RunSteps(1, &ran);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("step 1 failed"));
  EXPECT_EQ(ran, 2);  // step 2 never ran
}

TEST(ReturnIfErrorTest, ContinuesOnOk) {
  int ran = 0;
  EXPECT_TRUE(RunSteps(-1, &ran).ok());
  EXPECT_EQ(ran, 3);
}

StatusOr<int> ParsePositive(int x) {
  LOCUS_RETURN_IF_ERROR(x > 0 ? Status::Ok() : InvalidArgument("x must be > 0"));
  return x * 2;
}

TEST(ReturnIfErrorTest, WorksInFunctionsReturningStatusOr) {
  StatusOr<int> good = ParsePositive(3);
  ASSERT_TRUE(good.ok());
  EXPECT_EQ(*good, 6);
  StatusOr<int> bad = ParsePositive(0);
  EXPECT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(bad.status().message(), "x must be > 0");
}

}  // namespace
}  // namespace locus
