function m = kb_project_points(X, p)
  % KB_PROJECT_POINTS  Forward model from camera-frame points X (N x 3).
  %   theta = atan2(sqrt(X^2+Y^2), Z), phi = atan2(Y, X) (0 on the axis).
  rho = sqrt(X(:,1).^2 + X(:,2).^2);
  m = kb_project_dirs(atan2(rho, X(:,3)), atan2(X(:,2), X(:,1)), p);
end
